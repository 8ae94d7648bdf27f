// The task's metrics (Goal Progress, oracle-stopping GP, navigation error, success within 3 m, oracle
// success, SPL, path length, per-question GP) and the RMM/CVDN results file.
#ifndef NAVCHAT_SIMULATOR_METRICS_H_
#define NAVCHAT_SIMULATOR_METRICS_H_

#include <span>
#include <string>
#include "absl/strings/string_view.h"
#include <vector>

#include "absl/status/statusor.h"
#include "simulator/episode.h"

namespace navchat::sim {

inline constexpr double kSuccessRadius = 3.0;  // metres
inline constexpr int kActionsPerQuestion = 4;

// What success, navigation error and SPL are measured against. Goal Progress always uses the end
// viewpoints (min over them), as the paper defines it.
enum class GoalKind {
  kEndViewpoints,   // the goal room: min over end_panos (the paper's intent)
  kPlannerPathEnd,  // planner_path[-1] (how NDH's R2R_success was computed)
  kPlayerPathEnd,   // player_path[-1] (what the released RMM code uses)
  // trusted_path[-1]: NDH's mixed path, player_path when it passes planner_path[-1] after its start,
  // else planner_path (tasks/NDH/env.py)
  kTrustedPathEnd,
};
// end_panos|planner_path|player_path|trusted_path
absl::StatusOr<GoalKind> ParseGoalKind(absl::string_view name);
std::string GoalKindName(GoalKind goal);
// NDH's trusted path (see kTrustedPathEnd); empty when the episode lacks a planner or player path.
const std::vector<int>& TrustedPath(const Episode& episode);

// Success, errors and SPL against one goal viewpoint.
struct PathGoalScore {
  GoalKind goal = GoalKind::kPlannerPathEnd;
  double nav_error = 0, oracle_nav_error = 0, shortest_length = 0, spl = 0;
  bool success = false, oracle_success = false;
};
struct ItemScore {
  std::string inst_idx;
  double goal_progress = 0;         // ceiling - min_e d(final, e)
  double oracle_goal_progress = 0;  // ceiling - min over the trajectory of min_e d(p, e)
  double ceiling = 0;               // min_e d(start, e)
  double nav_error = 0;             // d(final, goal)
  double oracle_nav_error = 0;      // min over the trajectory of d(p, goal)
  double path_length = 0;           // metres walked
  double shortest_length = 0;       // d(start, goal)
  bool success = false;             // nav_error < 3 m
  bool oracle_success = false;      // oracle_nav_error < 3 m
  double spl = 0;                   // success * shortest / max(length, shortest)
  int points = 0;                   // trajectory points
  // GP at trajectory point 4k (k = 1, 2, ...: after each question's 4 actions), then the final GP.
  std::vector<double> gp_curve;
  // GP at every trajectory point (the start's is 0): GP after question k is read off it at the next
  // question's nav_idx, whatever the questions' spacing.
  std::vector<double> gp_per_point;
  // An NDH instance's (planner and player paths known): against planner_path[-1], player_path[-1] and
  // trusted_path[-1], in that order, as tasks/NDH/eval.py measures them. Empty for other episodes.
  std::vector<PathGoalScore> path_goals;
};

// Scores a trajectory of viewpoint indices, one point per recorded step, starting at the episode's
// start. InvalidArgument naming the step for a wrong start or a move between non-adjacent
// viewpoints; FailedPrecondition when the goal is unreachable from the start.
absl::StatusOr<ItemScore> ScoreTrajectory(const Scene& scene, const Episode& episode,
                                          std::span<const int> trajectory, GoalKind goal);

struct Summary {
  int scored = 0;
  int invalid = 0;
  int missing = 0;
  double goal_progress = 0, oracle_goal_progress = 0, ceiling = 0;
  double nav_error = 0, oracle_nav_error = 0, path_length = 0;
  double success_rate = 0, oracle_success_rate = 0, spl = 0;
};
Summary Summarize(std::span<const ItemScore> items);

// One entry of a results file: {"inst_idx": "12", "trajectory": [[viewpoint, heading, elevation], ...]}.
struct TrajectoryPoint {
  std::string viewpoint;
  double heading = 0;
  double elevation = 0;
};
struct ResultEntry {
  std::string inst_idx;
  std::vector<TrajectoryPoint> trajectory;
};

absl::StatusOr<std::vector<ResultEntry>> ParseResults(absl::string_view json_text, absl::string_view source);
absl::StatusOr<std::vector<ResultEntry>> ReadResults(const std::string& path);
// `numeric_ids`: an inst_idx made of digits is written as a JSON number, as the CVDN leaderboard's NDH
// submissions have it (tasks/NDH/eval.py matches ids as the NDH file's integers).
std::string ResultsToJson(std::span<const ResultEntry> results, bool numeric_ids = false);
// Writes through a temporary file and a rename, so a reader never sees half a file.
absl::Status WriteResults(const std::string& path, std::span<const ResultEntry> results, bool numeric_ids = false);

struct ItemError {
  std::string inst_idx;
  std::string message;
};
struct ScoreReport {
  std::vector<ItemScore> items;
  std::vector<ItemError> errors;  // every invalid, unknown, duplicate or missing item, none dropped
  Summary summary;
};
// Scores every result against its episode (matched by inst_idx).
ScoreReport ScoreResults(const World& world, std::span<const Episode> episodes,
                         std::span<const ResultEntry> results, GoalKind goal);

// The CVDN leaderboard's NDH figures (tasks/NDH/eval.py) of one instance, success, errors and SPL
// against `goal` (its path_type; end_panos too): dist_to_end_reduction is Goal Progress;
// oracle_path_success is the oracle success against planner_path[-1], whatever the goal.
struct NdhItem {
  std::string inst_idx;
  double dist_to_end_reduction = 0, nav_error = 0, oracle_error = 0, length = 0, shortest_length = 0, spl = 0;
  bool success = false, oracle_success = false, oracle_path_success = false;
};
// FailedPrecondition naming the instance when `score` has no path goals (not an NDH instance).
absl::StatusOr<NdhItem> NdhItemOf(const ItemScore& score, GoalKind goal);
struct NdhSummary {
  int instances = 0;
  double length = 0, nav_error = 0, oracle_error = 0, success_rate = 0, oracle_success_rate = 0,
         oracle_path_success_rate = 0, spl = 0, dist_to_end_reduction = 0;
};
NdhSummary SummarizeNdh(std::span<const NdhItem> items);
// {"goal", "summary": {eval.py's keys}, "items": [{"inst_idx", ...}]}: what navchat eval --task ndh
// writes as ndh_<condition>.json and navchat score --task ndh reproduces offline.
std::string NdhScoresJson(GoalKind goal, std::span<const NdhItem> items);

// Writes `contents` to `path` through a temporary file in the same folder and a rename.
absl::Status WriteFileAtomically(const std::string& path, absl::string_view contents);

}  // namespace navchat::sim

#endif  // NAVCHAT_SIMULATOR_METRICS_H_
