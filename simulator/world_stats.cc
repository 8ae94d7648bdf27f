#include "simulator/world_stats.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include "nlohmann/json.hpp"
#include "simulator/catalogue.h"

namespace navchat::sim {
namespace {

class Accumulator {
 public:
  void Add(double x) {
    sum_ += x;
    min_ = std::min(min_, x);
    max_ = std::max(max_, x);
    ++n_;
  }
  StatSummary Get() const { return n_ == 0 ? StatSummary{} : StatSummary{sum_ / n_, min_, max_, static_cast<int>(n_)}; }

 private:
  double sum_ = 0, min_ = std::numeric_limits<double>::infinity(), max_ = -std::numeric_limits<double>::infinity();
  long n_ = 0;
};

nlohmann::json ToJson(const StatSummary& s) {
  auto round = [](double x) { return std::round(x * 1000) / 1000; };
  return {{"mean", round(s.mean)}, {"min", round(s.min)}, {"max", round(s.max)}, {"n", s.count}};
}

}  // namespace

WorldStats ComputeWorldStats(const World& world) {
  WorldStats st;
  Accumulator viewpoints, floors, rooms, degree, edge, path, hops, objects;
  for (const auto& scene : world.scenes()) {
    ++st.houses;
    viewpoints.Add(scene->num_included());
    floors.Add(scene->num_floors());
    rooms.Add(static_cast<double>(scene->rooms().size()));
    std::vector<int> per_room(scene->rooms().size(), 0);
    for (const ObjectPlacement& o : scene->objects()) {
      const int k = ObjectIndex(o.category);
      if (k < 0 || k >= kNumCvdnTargets) continue;  // the 81 CVDN categories, as the real annotations
      for (int r : o.rooms) ++per_room[r];
    }
    for (int c : per_room) objects.Add(c);
    st.target_tuples += static_cast<int>(world.TargetTuples(scene->scan()).size());
    for (int i = 0; i < scene->num_viewpoints(); ++i) {
      if (!scene->viewpoint(i).included) continue;
      degree.Add(static_cast<double>(scene->Neighbors(i).size()));
      for (size_t k = 0; k < scene->Neighbors(i).size(); ++k) {
        if (scene->Neighbors(i)[k] > i) edge.Add(scene->NeighborDistances(i)[k]);
      }
      for (int j = 0; j < scene->num_viewpoints(); ++j) {
        if (j == i || !scene->viewpoint(j).included || scene->PathNodes(i, j) == 0) continue;
        path.Add(scene->Distance(i, j));
        hops.Add(scene->PathNodes(i, j) - 1);
      }
    }
  }
  st.viewpoints = viewpoints.Get();
  st.floors = floors.Get();
  st.rooms = rooms.Get();
  st.degree = degree.Get();
  st.edge_length = edge.Get();
  st.path_length = path.Get();
  st.path_hops = hops.Get();
  st.objects_per_room = objects.Get();
  return st;
}

std::string WorldStatsJson(const WorldStats& s) {
  nlohmann::json j = {{"houses", s.houses},
                      {"viewpoints_per_house", ToJson(s.viewpoints)},
                      {"floors_per_house", ToJson(s.floors)},
                      {"rooms_per_house", ToJson(s.rooms)},
                      {"degree", ToJson(s.degree)},
                      {"edge_length_m", ToJson(s.edge_length)},
                      {"path_length_m", ToJson(s.path_length)},
                      {"path_hops", ToJson(s.path_hops)},
                      {"objects_per_room", ToJson(s.objects_per_room)},
                      {"target_tuples", s.target_tuples}};
  return j.dump();
}

}  // namespace navchat::sim
