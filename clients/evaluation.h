// Remote evaluation: games over a split under each dialogue condition, the paper's Table 2 figures,
// and the files: games.jsonl (one line per finished game, appended as it finishes, so --resume goes on
// where a killed run stopped), results_<condition>.json (the RMM/CVDN results format), gps_<condition>.csv
// (GP after each question), gp_per_question.png (Figure 5), summary.json. Scores come from the
// simulator under the caller's credential; the client never needs the goals.
#ifndef NAVCHAT_CLIENTS_EVALUATION_H_
#define NAVCHAT_CLIENTS_EVALUATION_H_

#include <functional>
#include <iosfwd>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "navchat/v1/agents.pb.h"

namespace navchat::clients {

struct EvalConfig {
  std::string split;
  std::vector<v1::HistoryCondition> histories = {v1::HISTORY_ALL};
  v1::GameOptions game;       // history is set per condition
  std::string out_dir;
  bool resume = false;        // keep the games already in out_dir/games.jsonl
  int limit = 0;              // the first `limit` episodes; 0: all
  int parallel = 1;           // games in flight at once
  bool progress_bar = true;
};

struct ConditionSummary {
  v1::HistoryCondition history = v1::HISTORY_ALL;
  int games = 0, failed = 0, scored = 0;
  double goal_progress = 0, oracle_goal_progress = 0, success = 0, spl = 0;
  double bleu_questions = -1, bleu_answers = -1;  // -1: no human dialogue to compare with
  std::vector<double> gp_per_question;            // mean GP after question k (games that got that far)
};

struct EvalSummary {
  std::string split;
  int branches = 1;
  std::string navigator, guide;  // policies
  std::vector<ConditionSummary> conditions;
  int played = 0;       // games played by this run (not kept from an earlier one)
  double seconds = 0;
};

// Plays one game; an error marks that episode failed (and the evaluation goes on).
using PlayGameFn = std::function<absl::StatusOr<v1::GameRecord>(const v1::Episode&, const v1::GameOptions&)>;

absl::StatusOr<EvalSummary> Evaluate(const std::vector<v1::Episode>& episodes, const EvalConfig& config,
                                     const PlayGameFn& play, std::ostream& progress);

// "target", "last-qa", "all".
absl::StatusOr<v1::HistoryCondition> ParseHistoryCondition(absl::string_view name);
std::string HistoryConditionName(v1::HistoryCondition h);

// The paper's Table 2 layout: GP per conditioning, oracle-stopping GP, BLEU of questions and answers,
// success, SPL.
std::string FormatTable(const EvalSummary& summary);

}  // namespace navchat::clients

#endif  // NAVCHAT_CLIENTS_EVALUATION_H_
