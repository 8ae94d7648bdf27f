#include "simulator/planner.h"

#include <limits>
#include <queue>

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

std::vector<double> ForwardDistances(const Scene& scene, std::span<const int> end_viewpoints) {
  const int n = scene.num_viewpoints();
  std::vector<std::vector<std::pair<int, double>>> reverse(n);  // y -> [(x, length)]
  for (int x = 0; x < n; ++x) {
    if (!scene.viewpoint(x).included) continue;
    int last = -1;
    for (int view = 0; view < kNumViews; ++view) {
      const std::span<const NavigableEntry> nav = scene.Navigable(x, view);
      if (nav.empty() || nav[0].viewpoint == last) continue;
      last = nav[0].viewpoint;
      auto& into = reverse[last];
      if (into.empty() || into.back().first != x) into.emplace_back(x, nav[0].distance);
    }
  }
  std::vector<double> dist(n, std::numeric_limits<double>::infinity());
  using Item = std::pair<double, int>;
  std::priority_queue<Item, std::vector<Item>, std::greater<>> queue;
  for (int e : end_viewpoints) {
    if (e >= 0 && e < n) dist[e] = 0, queue.push({0.0, e});
  }
  while (!queue.empty()) {
    auto [d, y] = queue.top();
    queue.pop();
    if (d > dist[y]) continue;
    for (auto [x, length] : reverse[y]) {
      if (d + length < dist[x]) dist[x] = d + length, queue.push({dist[x], x});
    }
  }
  return dist;
}

WalkableEdges CountWalkableEdges(const Scene& scene) {
  WalkableEdges out;
  for (int v = 0; v < scene.num_viewpoints(); ++v) {
    if (!scene.viewpoint(v).included) continue;
    for (int u : scene.Neighbors(v)) {
      ++out.edges;
      bool first = false;
      for (int view = 0; view < kNumViews && !first; ++view) {
        const std::span<const NavigableEntry> nav = scene.Navigable(v, view);
        first = !nav.empty() && nav[0].viewpoint == u;
      }
      out.walkable += first;
    }
  }
  return out;
}

}  // namespace navchat::sim
