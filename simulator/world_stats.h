// The statistics `navchat world stats` prints, for generated and real houses alike.
#ifndef NAVCHAT_SIMULATOR_WORLD_STATS_H_
#define NAVCHAT_SIMULATOR_WORLD_STATS_H_

#include <string>

#include "simulator/world.h"

namespace navchat::sim {

struct StatSummary {
  double mean = 0, min = 0, max = 0;
  int count = 0;
};

struct WorldStats {
  int houses = 0;
  StatSummary viewpoints;      // included, per house
  StatSummary floors;          // per house
  StatSummary rooms;           // annotated rooms per house
  StatSummary degree;          // per included viewpoint
  StatSummary edge_length;     // metres, per edge
  StatSummary path_length;     // metres, over all reachable ordered pairs
  StatSummary path_hops;       // edges, over the same pairs
  StatSummary objects_per_room;  // CVDN target categories per annotated room
  int target_tuples = 0;
};

WorldStats ComputeWorldStats(const World& world);
std::string WorldStatsJson(const WorldStats& stats);  // one JSON object on one line

}  // namespace navchat::sim

#endif  // NAVCHAT_SIMULATOR_WORLD_STATS_H_
