// Top-down maps of a house floor with OpenCV, like Figure 4 of the paper: rooms coloured by type and
// labelled (each the hull of its viewpoints), edges and viewpoints, and optionally a trajectory, the
// start, the goal room and the guide's next hops.
#ifndef NAVCHAT_CLIENTS_MAP_RENDER_H_
#define NAVCHAT_CLIENTS_MAP_RENDER_H_

#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "simulator/scene.h"

namespace navchat::clients {

struct MapOptions {
  int floor = -1;                     // -1: the start's floor, else the trajectory's, else 0
  std::vector<int> trajectory;        // viewpoints
  int start = -1;                     // viewpoint
  std::vector<int> goal_viewpoints;   // the goal room
  std::vector<int> planner_path;      // the guide's next hops, the current viewpoint first
  double pixels_per_metre = 50;
  // Non-empty: draw only these viewpoints, their edges and the parts of rooms they make (the map of
  // what a navigator has visited); the floor's extent is theirs.
  std::vector<int> only;
};

// PNG bytes; InvalidArgument naming the floor or viewpoint when out of range.
absl::StatusOr<std::string> RenderMapPng(const sim::Scene& scene, const MapOptions& options);

}  // namespace navchat::clients

#endif  // NAVCHAT_CLIENTS_MAP_RENDER_H_
