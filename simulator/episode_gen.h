// Episodes on any house, generated or real, by CVDN's recipe (generate_start_end_pairs.py): for each
// object, the start is the viewpoint farthest (L2 norm over the object's rooms of the node count of
// the shortest path to the room) from all of them; one game per room, kept when the start lies
// outside it and the nearest goal viewpoint is 4..35 nodes away. Games get scripted dialogues.
#ifndef NAVCHAT_SIMULATOR_EPISODE_GEN_H_
#define NAVCHAT_SIMULATOR_EPISODE_GEN_H_

#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "simulator/world.h"

namespace navchat::sim {

// The recipe's set-ups for `scene`, objects in fewer than `min_rooms` rooms skipped (and, with
// `cvdn_targets_only`, objects outside the 81 CVDN target categories); in the order of
// scene.objects(), then room.
std::vector<TargetTuple> RecipeTargetTuples(const Scene& scene, int min_rooms = 1, bool cvdn_targets_only = false);

struct GeneratedGames {
  std::string target_tuples;                                   // house_target_tuple.json
  std::vector<std::pair<std::string, std::string>> split_files;  // split -> CVDN games JSON
};

// Set-ups (objects in at least two rooms) whose goal room actions can reach from the start
// (ForwardDistances) for every scan, each played by the shortest-path navigator
// with the scripted questioner and guide (a question at the start, then every 3-6 hops). `split_of`
// gives each scan's split; a `val_seen_fraction` of the train scans' games go to val_seen.
absl::StatusOr<GeneratedGames> GenerateGames(const World& world, const std::vector<std::string>& scans,
                                             const std::vector<std::string>& split_of, uint64_t seed,
                                             double val_seen_fraction);

}  // namespace navchat::sim

#endif  // NAVCHAT_SIMULATOR_EPISODE_GEN_H_
