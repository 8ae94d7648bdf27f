// Top-down maps of a house floor with OpenCV, like Figure 4 of the paper: rooms coloured by type and
// labelled (each the hull of its viewpoints), edges and viewpoints, and optionally a trajectory, the
// start, the goal room and the guide's next hops.
#ifndef NAVCHAT_CLIENTS_MAP_RENDER_H_
#define NAVCHAT_CLIENTS_MAP_RENDER_H_

#include <cmath>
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
  double heading = std::nan("");      // radians, clockwise from +y: an arrow at the trajectory's end
  bool title = true;                  // the scan and "floor F of N" across the top (the page has its own)
};

// How maps and players name a room: its type ("kitchen"), or for a region without one its landmarks
// ("room with the stairs and the window": stairs first, then its first two objects), "unnamed room"
// when it has none. The same words for every seat and every map.
std::string RegionName(const sim::Scene& scene, int room);

// PNG bytes; InvalidArgument naming the floor or viewpoint when out of range.
absl::StatusOr<std::string> RenderMapPng(const sim::Scene& scene, const MapOptions& options);

// The floors a game touches, lowest first: its start's, its trajectory's and its goal room's; floor 0
// alone when it has none of them.
std::vector<int> FloorsOf(const sim::Scene& scene, const MapOptions& options);
// RenderMapPng of each of FloorsOf(options)'s floors (options.floor ignored), one above the other, as one
// PNG: a game that takes the stairs shows where it went and the goal room.
absl::StatusOr<std::string> RenderFloorsPng(const sim::Scene& scene, const MapOptions& options);

}  // namespace navchat::clients

#endif  // NAVCHAT_CLIENTS_MAP_RENDER_H_
