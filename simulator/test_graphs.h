// Small hand-made connectivity files for unit tests.
#ifndef NAVCHAT_SIMULATOR_TEST_GRAPHS_H_
#define NAVCHAT_SIMULATOR_TEST_GRAPHS_H_

#include <string>
#include <vector>

#include "nlohmann/json.hpp"

namespace navchat::sim::testing {

struct TestNode {
  std::string id;
  double x, y, z;
  bool included = true;
};

// Connectivity JSON for `nodes` with undirected `edges` (index pairs); `asymmetric` adds a one-way
// unobstructed entry i -> j.
inline std::string ConnectivityJson(const std::vector<TestNode>& nodes, const std::vector<std::pair<int, int>>& edges,
                                    std::pair<int, int> asymmetric = {-1, -1}) {
  const size_t n = nodes.size();
  std::vector<std::vector<bool>> un(n, std::vector<bool>(n, false));
  for (auto [a, b] : edges) un[a][b] = un[b][a] = true;
  if (asymmetric.first >= 0) un[asymmetric.first][asymmetric.second] = true;
  nlohmann::json items = nlohmann::json::array();
  for (size_t i = 0; i < n; ++i) {
    items.push_back({{"image_id", nodes[i].id},
                     {"pose", {1, 0, 0, nodes[i].x, 0, 1, 0, nodes[i].y, 0, 0, 1, nodes[i].z, 0, 0, 0, 1}},
                     {"included", nodes[i].included},
                     {"visible", un[i]},
                     {"unobstructed", un[i]},
                     {"height", 1.5}});
  }
  return items.dump();
}

// A plus-shaped graph: centre c at the origin, n(orth) at +y 2 m, e(ast) +x 2 m, s(outh) -y 2 m,
// w(est) -x 2 m, and ne at (1.5, 2.5): within 40 degrees of north but further off centre than n.
// x is an excluded viewpoint.
inline std::string PlusGraph() {
  return ConnectivityJson({{"c", 0, 0, 1.5},
                           {"n", 0, 2, 1.5},
                           {"e", 2, 0, 1.5},
                           {"s", 0, -2, 1.5},
                           {"w", -2, 0, 1.5},
                           {"ne", 1.5, 2.5, 1.5},
                           {"x", 5, 5, 1.5, false}},
                          {{0, 1}, {0, 2}, {0, 3}, {0, 4}, {0, 5}, {1, 5}, {0, 6}});
}

}  // namespace navchat::sim::testing

#endif  // NAVCHAT_SIMULATOR_TEST_GRAPHS_H_
