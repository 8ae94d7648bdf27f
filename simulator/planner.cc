#include "simulator/planner.h"

#include <algorithm>
#include <limits>

namespace navchat::sim {

std::optional<int> PlannerEnd(const Scene& scene, int from, std::span<const int> end_viewpoints) {
  std::optional<int> best;
  int best_nodes = std::numeric_limits<int>::max();
  for (int e : end_viewpoints) {
    const int nodes = scene.PathNodes(from, e);
    if (nodes > 0 && nodes < best_nodes) {
      best_nodes = nodes;
      best = e;
    }
  }
  return best;
}

std::vector<int> PlannerPath(const Scene& scene, int from, std::span<const int> end_viewpoints, int hops) {
  std::optional<int> end = PlannerEnd(scene, from, end_viewpoints);
  if (!end) return {};
  std::vector<int> path = scene.Path(from, *end);
  if (static_cast<int>(path.size()) > hops + 1) path.resize(hops + 1);
  return path;
}

double DistanceToNearest(const Scene& scene, int from, std::span<const int> end_viewpoints) {
  double best = std::numeric_limits<double>::infinity();
  for (int e : end_viewpoints) best = std::min(best, scene.Distance(from, e));
  return best;
}

}  // namespace navchat::sim
