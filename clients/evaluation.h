// Remote evaluation, the runner and its writers: games over a split under each dialogue condition
// (played by a PlayGameFn: the game engine, here or in a coordinator), the figures from the engine's
// aggregator, and the files: games.jsonl (one line per finished game, appended as it finishes, so --resume goes on
// where a killed run stopped), results_<condition>.json (the RMM/CVDN results format), gps_<condition>.csv
// (GP after each question), gp_per_question.png (Figure 5), summary.json. Scores come from the
// simulator under the caller's credential; the client never needs the goals.
// The NDH task (game.task): results_<condition>.json is the CVDN leaderboard's submission (integer
// inst_idx), ndh_<condition>.json its figures per instance and mean (sim::NdhScoresJson, what navchat
// score --task ndh reproduces offline); no gps file or plot (NDH asks nothing).
#ifndef NAVCHAT_CLIENTS_EVALUATION_H_
#define NAVCHAT_CLIENTS_EVALUATION_H_

#include <functional>
#include <iosfwd>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"
#include "engine/aggregate.h"
#include "navchat/v1/agents.pb.h"
#include "simulator/metrics.h"

namespace navchat::clients {

struct EvalConfig {
  std::string split;
  std::vector<v1::HistoryCondition> histories = {v1::HISTORY_ALL};
  v1::GameOptions game;       // history is set per condition
  std::string out_dir;
  bool resume = false;        // keep the games already in out_dir/games.jsonl
  int limit = 0;              // the first `limit` episodes; 0: all
  int parallel = 1;           // games in flight at once
  // Shard `shard` of `shards`: every shards-th episode of the (limited) split from index `shard` on; its
  // out_dir also gets shard.json for MergeShards.
  int shard = 0, shards = 1;
  bool progress_bar = true;
  // Creates an evaluation run of a split (the simulator's CreateRun under the caller's credential);
  // each condition's games play in a run of their own, so a hidden split's games can be scored (once
  // each). Unset, or refused for want of the evaluator role: games play in no run.
  std::function<absl::StatusOr<std::string>(const std::string& split, int max_actions)> create_run;
  // NDH games: what success, errors and SPL are measured against (planner_path, player_path, trusted_path).
  sim::GoalKind ndh_goal = sim::GoalKind::kPlannerPathEnd;
};

using engine::ConditionSummary;

struct EvalSummary {
  std::string split;
  int branches = 1;
  v1::GameOptions game;          // the options every game was played with (history aside), defaults filled
  std::string navigator, guide;  // policies
  std::vector<ConditionSummary> conditions;
  int played = 0;       // games played by this run (not kept from an earlier one)
  double seconds = 0;
  sim::GoalKind ndh_goal = sim::GoalKind::kPlannerPathEnd;
};

// Plays one game; an error marks that episode failed (and the evaluation goes on).
using PlayGameFn = std::function<absl::StatusOr<v1::GameRecord>(const v1::Episode&, const v1::GameOptions&)>;

absl::StatusOr<EvalSummary> Evaluate(const std::vector<v1::Episode>& episodes, const EvalConfig& config,
                                     const PlayGameFn& play, std::ostream& progress);

// "I/N" (0 <= I < N); InvalidArgument naming the spec otherwise.
absl::Status ParseShard(absl::string_view spec, int* shard, int* shards);

// navchat eval merge: the shards' folders (every shard of one sharded run, once) joined into `out_dir`
// as one unsharded run writes it: games.jsonl (by condition, in split order), results_*, gps_*, the plot
// and summary.json. InvalidArgument naming a missing, repeated or foreign shard.
absl::StatusOr<EvalSummary> MergeShards(const std::vector<std::string>& dirs, const std::string& out_dir);

// One line of games.jsonl (no newline): {"history", "episode_id", "ok", and "record" or "error"}. Every
// writer of game records uses it, so navchat replay, --resume and navchat human export read them all.
std::string GameLogLine(v1::HistoryCondition history, const std::string& episode_id,
                        const absl::StatusOr<v1::GameRecord>& record);

// The paper's Table 2 layout: GP per conditioning, oracle-stopping GP, BLEU of questions and answers,
// success, SPL. For the NDH task, the leaderboard's figures, one row per condition.
std::string FormatTable(const EvalSummary& summary);

}  // namespace navchat::clients

#endif  // NAVCHAT_CLIENTS_EVALUATION_H_
