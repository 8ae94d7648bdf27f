// An immutable scene graph: viewpoints, undirected navigation edges, visibility, floors, rooms and
// objects, with all-pairs shortest paths and the per-view navigable tables of the Matterport3D
// simulator precomputed. Shared between threads as std::shared_ptr<const Scene>.
#ifndef NAVCHAT_SIMULATOR_SCENE_H_
#define NAVCHAT_SIMULATOR_SCENE_H_

#include <cstdint>
#include <memory>
#include <numbers>
#include <cmath>
#include <optional>
#include <span>
#include <string>
#include "absl/strings/string_view.h"
#include <vector>

#include "Eigen/Core"
#include "absl/container/flat_hash_map.h"
#include "absl/status/statusor.h"

namespace navchat::sim {

inline constexpr int kHeadingSteps = 12;     // 30 degree heading steps
inline constexpr int kElevationLevels = 3;   // -30, 0, +30 degrees
inline constexpr int kNumViews = kHeadingSteps * kElevationLevels;
inline constexpr double kAngleStep = std::numbers::pi / 6.0;
// MatterSim's horizontal test: cos(vfov * width / height / 2) with vfov 60 deg at 640x480.
inline constexpr double kHalfFovRadians = 40.0 * std::numbers::pi / 180.0;

struct Viewpoint {
  std::string id;
  Eigen::Vector3d position = Eigen::Vector3d::Zero();  // camera position, metres, z up
  double camera_height = 0.0;                          // above the floor
  bool included = true;
  int floor = -1;  // level, 0 = lowest; -1 when not included
  int room = -1;   // index into Scene::rooms(); -1 when unannotated
};

// A region of the house (CVDN's region index), with its viewpoints.
struct Room {
  std::string region;    // region id as the annotation files spell it
  std::string category;  // a room type ("bedroom"); empty when unknown
  bool category_inferred = false;  // guessed from the room's objects (real houses)
  std::vector<int> viewpoints;
};

// An object category present in some rooms (indices into Scene::rooms()).
struct ObjectPlacement {
  std::string category;
  std::vector<int> rooms;
};

// A viewpoint that `forward` could reach from a given view, relative to that view.
struct NavigableEntry {
  int viewpoint;
  float rel_heading;    // radians, positive to the right
  float rel_elevation;  // radians, relative to the camera pitch
  float distance;       // metres
};

// What a loader hands to Scene::Build. Indices refer to `viewpoints` (file order).
struct SceneData {
  std::string scan;
  std::string source;  // file name, used in error messages
  std::vector<Viewpoint> viewpoints;
  std::vector<std::vector<int>> unobstructed;  // per viewpoint: j with unobstructed[j] true
  std::vector<std::vector<int>> visible;       // per viewpoint: j with visible[j] true
  std::vector<Room> rooms;                     // optional annotations
  std::vector<ObjectPlacement> objects;        // optional annotations
};

class Scene {
 public:
  // InvalidArgument naming `data.source` and the element when the data is inconsistent: an index out
  // of range, a duplicate viewpoint id, an asymmetric `unobstructed` relation between included
  // viewpoints, a room or object naming an unknown viewpoint or room.
  static absl::StatusOr<std::shared_ptr<const Scene>> Build(SceneData data);

  const std::string& scan() const { return scan_; }
  const std::string& source() const { return source_; }

  // All viewpoints of the file, included or not; indices are file positions.
  int num_viewpoints() const { return static_cast<int>(viewpoints_.size()); }
  int num_included() const { return num_included_; }
  int num_edges() const { return num_edges_; }  // undirected, between included viewpoints
  int num_floors() const { return num_floors_; }
  const Viewpoint& viewpoint(int i) const { return viewpoints_[i]; }
  std::span<const Viewpoint> viewpoints() const { return viewpoints_; }
  std::optional<int> Find(absl::string_view id) const;

  // Included neighbours of an included viewpoint, in increasing index, with edge lengths.
  std::span<const int> Neighbors(int i) const;
  std::span<const double> NeighborDistances(int i) const;
  bool Adjacent(int i, int j) const;
  bool Visible(int i, int j) const;

  // Shortest paths (Dijkstra with networkx's tie-breaking, rooted at `from`).
  // Distance is +inf and PathNodes 0 when `to` cannot be reached; NextHop is -1 then and when
  // from == to.
  double Distance(int from, int to) const { return dist_[Index(from, to)]; }
  int NextHop(int from, int to) const { return next_[Index(from, to)]; }
  int PathNodes(int from, int to) const { return nodes_[Index(from, to)]; }
  std::vector<int> Path(int from, int to) const;  // empty when unreachable

  // The navigable viewpoints from `viewpoint` looking at `view` (heading step + 12 * elevation
  // level), nearest the view centre first, the current viewpoint left out.
  std::span<const NavigableEntry> Navigable(int viewpoint, int view) const;

  const std::vector<Room>& rooms() const { return rooms_; }
  const std::vector<ObjectPlacement>& objects() const { return objects_; }
  std::optional<int> FindRoom(absl::string_view region) const;
  const ObjectPlacement* FindObject(absl::string_view category) const;

 private:
  Scene() = default;
  size_t Index(int from, int to) const { return static_cast<size_t>(from) * viewpoints_.size() + to; }
  void ComputeFloors();
  void ComputeShortestPaths();
  void ComputeNavigable();

  std::string scan_;
  std::string source_;
  std::vector<Viewpoint> viewpoints_;
  absl::flat_hash_map<std::string, int> index_;
  int num_included_ = 0;
  int num_edges_ = 0;
  int num_floors_ = 0;
  std::vector<int> adj_offsets_;
  std::vector<int> adj_;
  std::vector<double> adj_dist_;
  std::vector<uint64_t> visible_bits_;
  std::vector<double> dist_;
  std::vector<int16_t> next_;
  std::vector<int16_t> pred_;
  std::vector<uint16_t> nodes_;
  std::vector<int> nav_offsets_;
  std::vector<NavigableEntry> nav_;
  std::vector<Room> rooms_;
  std::vector<ObjectPlacement> objects_;
  absl::flat_hash_map<std::string, int> room_index_;
};

// Heading in radians -> step 0..11 as MatterSim's discretised setHeadingElevation does
// (wrap to [0, 2pi), round half away from zero, 12 -> 0).
int HeadingStep(double heading_radians);
// Elevation in radians -> level 0 (-30), 1 (0), 2 (+30), snapping at +-15 degrees.
int ElevationLevel(double elevation_radians);
// The simulator's heading (radians, 0 = +y, clockwise) of the direction from one viewpoint to another.
inline double HeadingTo(const Scene& scene, int from, int to) {
  const Eigen::Vector3d d = scene.viewpoint(to).position - scene.viewpoint(from).position;
  return std::atan2(d.x(), d.y());
}

inline int ViewIndex(int heading_step, int elevation_level) {
  return heading_step + kHeadingSteps * elevation_level;
}

}  // namespace navchat::sim

#endif  // NAVCHAT_SIMULATOR_SCENE_H_
