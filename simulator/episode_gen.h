// Episodes on any house, generated or real, by CVDN's recipe (generate_start_end_pairs.py): for each
// object, the start is the viewpoint farthest (L2 norm over the object's rooms of the node count of
// the shortest path to the room) from all of them; one game per room, kept when the start lies
// outside it and the nearest goal viewpoint is 4..35 nodes away. Games get scripted dialogues.
#ifndef NAVCHAT_SIMULATOR_EPISODE_GEN_H_
#define NAVCHAT_SIMULATOR_EPISODE_GEN_H_

#include <map>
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

struct ScriptOptions {
  uint64_t seed = 1;
  int games_per_setup = 1;          // dialogue variants per set-up: schedules, start headings, wordings
  double val_seen_fraction = 0.15;  // of the train houses' set-ups, held out as val_seen
  // Each game ends with an exchange in the goal room (the guide says it is there; the navigator's example
  // from it is the stop): what a navigator needs to learn to stop when told it has arrived.
  bool arrival_exchange = false;
};

struct ScriptedGames {
  std::vector<std::pair<std::string, std::string>> split_files;  // train, val_seen, val_unseen, test -> CVDN JSON
  std::map<std::string, int> games;                              // per split
  int setups = 0;                                                // read
  std::vector<std::string> dropped;                              // set-ups not played, each with why
  int houses_without_split = 0;
};

// Scripted games on the world's own set-ups (house_target_tuple.json, e.g. the 1,629 real CVDN ones),
// from their start viewpoints, played like GenerateGames' games with the world's rooms and objects.
// `split_of_scan` gives each house's split (matterport/splits.json): train houses' set-ups go to train
// or, a deterministic `val_seen_fraction` of them, to val_seen; val_unseen and test houses' to their
// split only. A set-up whose goal room no action sequence reaches is dropped, with the reason.
absl::StatusOr<ScriptedGames> ScriptGames(const World& world, const std::map<std::string, std::string>& split_of_scan,
                                         const ScriptOptions& options);

}  // namespace navchat::sim

#endif  // NAVCHAT_SIMULATOR_EPISODE_GEN_H_
