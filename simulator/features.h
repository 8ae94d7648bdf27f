// View features: for each of the 36 views of a viewpoint a fixed-length float vector. Semantic
// features are computed from the scene graph (docs/world.md lists them index by index); real image
// features come from the standard precomputed TSV (scanId, viewpointId, image_w, image_h, vfov,
// base64 float32[36][D]). Either way a FeatureStore answers "the 36 x D floats of this viewpoint".
#ifndef NAVCHAT_SIMULATOR_FEATURES_H_
#define NAVCHAT_SIMULATOR_FEATURES_H_

#include <memory>
#include <span>
#include <string>
#include <vector>

#include "absl/container/flat_hash_map.h"
#include "absl/status/statusor.h"
#include "absl/synchronization/mutex.h"
#include "simulator/world.h"

namespace navchat::sim {

// Offsets of the semantic feature vector.
struct SemanticLayout {
  int objects;        // Objects().size() object categories in this direction (max of 1/(1+d)); the
                      // current room's objects at 0.5 in every level view
  int rooms;          // kNumRoomTypes: room types in this direction (max of 1/(1+d))
  int current_room;   // kNumRoomTypes: the type of the room the viewpoint is in (one-hot, every view)
  int navigable;      // 2: navigable neighbours in view (count / 4, at most 1), 1/(1+d) of the nearest
  int door;           // 1: a navigable neighbour in another room (1/(1+d))
  int stairs;         // 2: a navigable neighbour more than 1 m up, down (1/(1+d))
  int angles;         // 4: sin, cos of the view's heading; sin, cos of its elevation
  int size;
};
const SemanticLayout& Semantic();

// The scene's semantic features: num_viewpoints x 36 x Semantic().size floats, view-major; zero for
// viewpoints that are not included. Deterministic.
std::vector<float> SemanticFeatures(const Scene& scene);

class FeatureStore {
 public:
  // Semantic features of `world`'s scenes, computed on first use per scene.
  static std::unique_ptr<FeatureStore> Semantic(std::shared_ptr<const World> world);
  // Reads a precomputed-feature TSV; errors name the file, line and field.
  static absl::StatusOr<std::unique_ptr<FeatureStore>> ReadTsv(const std::string& path);

  int dim() const { return dim_; }
  const std::string& kind() const { return kind_; }  // "semantic" or "tsv:<path>"
  // The 36 x dim() floats of a viewpoint; NotFound naming the scan and viewpoint.
  absl::StatusOr<std::span<const float>> Get(absl::string_view scan, absl::string_view viewpoint) const;

 private:
  FeatureStore() = default;
  int dim_ = 0;
  std::string kind_;
  std::shared_ptr<const World> world_;
  mutable absl::Mutex mu_;
  mutable absl::flat_hash_map<std::string, std::vector<float>> by_scan_ ABSL_GUARDED_BY(mu_);  // semantic
  absl::flat_hash_map<std::string, std::vector<float>> by_viewpoint_;  // tsv: "scan_viewpoint"
};

// Writes `rows` (scan, viewpoint, 36 x D floats) as a precomputed-feature TSV (640 x 480, vfov 60).
absl::Status WriteFeatureTsv(const std::string& path,
                             const std::vector<std::tuple<std::string, std::string, std::vector<float>>>& rows);

}  // namespace navchat::sim

#endif  // NAVCHAT_SIMULATOR_FEATURES_H_
