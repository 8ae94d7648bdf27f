// The set of scenes a server or tool works on, loaded from a Matterport connectivity directory and,
// optionally, the CVDN annotation files. Immutable once loaded.
#ifndef NAVCHAT_SIMULATOR_WORLD_H_
#define NAVCHAT_SIMULATOR_WORLD_H_

#include <memory>
#include <string>
#include "absl/strings/string_view.h"
#include <vector>

#include "absl/container/flat_hash_map.h"
#include "absl/status/statusor.h"
#include "simulator/scene.h"

namespace navchat::sim {

// One CVDN game set-up (a row of house_target_tuple.json), viewpoints as indices into its scene.
struct TargetTuple {
  std::string target;
  int start_viewpoint = -1;
  std::string end_region;
  std::vector<int> end_viewpoints;
  std::vector<int> end_hops;  // node counts of the paths to each end viewpoint, as the file gives
};

struct WorldOptions {
  std::string connectivity_dir;  // holds <scan>_connectivity.json
  std::string annotations_dir;   // optional: house_region_to_panorama.json, house_obj_regions.json,
                                 // house_target_tuple.json and house_region_categories.json (the last
                                 // two optional)
  std::vector<std::string> scans;  // empty: every scan in connectivity_dir
};

class World {
 public:
  // The scan's scene, or nullptr.
  const Scene* Find(absl::string_view scan) const;
  std::shared_ptr<const Scene> FindShared(absl::string_view scan) const;
  const std::vector<std::shared_ptr<const Scene>>& scenes() const { return scenes_; }  // sorted by scan
  // Game set-ups of `scan` (empty when none were loaded).
  const std::vector<TargetTuple>& TargetTuples(absl::string_view scan) const;
  bool has_annotations() const { return has_annotations_; }

 private:
  friend class WorldBuilder;
  std::vector<std::shared_ptr<const Scene>> scenes_;
  absl::flat_hash_map<std::string, int> index_;
  absl::flat_hash_map<std::string, std::vector<TargetTuple>> tuples_;
  bool has_annotations_ = false;
};

// Parses one connectivity file. `source` names it in errors ("<source>: [12].pose: expected an array").
absl::StatusOr<SceneData> ParseConnectivity(std::string scan, absl::string_view json_text, std::string source);

// In-memory files of a world, as the real data lays them out (used by the built-in sample and the
// generator): scan -> connectivity JSON text, and the three annotation files' texts (may be empty).
struct WorldFiles {
  std::vector<std::pair<std::string, std::string>> connectivity;
  std::string region_to_panorama;
  std::string obj_regions;
  std::string target_tuples;
  // Optional {scan: {region: room type}} (the generator writes it; real houses have none, and their
  // room types are inferred from their objects: InferRoomType).
  std::string region_categories;
};

// NotFound for a missing directory or file; InvalidArgument naming file and element for bad data.
absl::StatusOr<std::shared_ptr<const World>> LoadWorld(const WorldOptions& options);
absl::StatusOr<std::shared_ptr<const World>> LoadWorldFromFiles(const WorldFiles& files);

}  // namespace navchat::sim

#endif  // NAVCHAT_SIMULATOR_WORLD_H_
