// The guide's view of the way to go: the planner rule that reproduces every CVDN/NDH planner_path.
#ifndef NAVCHAT_SIMULATOR_PLANNER_H_
#define NAVCHAT_SIMULATOR_PLANNER_H_

#include <optional>
#include <span>
#include <vector>

#include "simulator/scene.h"

namespace navchat::sim {

inline constexpr int kPlannerHops = 5;

// The end viewpoint whose shortest (metric) path from `from` has the fewest nodes, the first in
// `end_viewpoints` order on ties; nullopt when none is reachable.
std::optional<int> PlannerEnd(const Scene& scene, int from, std::span<const int> end_viewpoints);

// The first `hops` hops of the shortest path to PlannerEnd, `from` included (1..hops+1 nodes);
// empty when no end viewpoint is reachable.
std::vector<int> PlannerPath(const Scene& scene, int from, std::span<const int> end_viewpoints,
                             int hops = kPlannerHops);

// min over end viewpoints of the graph distance (metres); +inf when none is reachable.
double DistanceToNearest(const Scene& scene, int from, std::span<const int> end_viewpoints);

// Distances (metres) to the nearest end viewpoint over the graph `forward` can walk: x -> y when y is
// first in some view of x (a neighbour always behind a nearer one in the same direction is not).
// +inf where the end viewpoints cannot be reached by actions.
std::vector<double> ForwardDistances(const Scene& scene, std::span<const int> end_viewpoints);

// Directed edges v -> u of the navigation graph, and how many of them `forward` can take (u is first
// in some view of v).
struct WalkableEdges {
  int edges = 0;
  int walkable = 0;
};
WalkableEdges CountWalkableEdges(const Scene& scene);

}  // namespace navchat::sim

#endif  // NAVCHAT_SIMULATOR_PLANNER_H_
