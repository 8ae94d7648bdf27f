// Game options: defaults, bounds and names (for flags, records and summaries).
#ifndef NAVCHAT_ENGINE_OPTIONS_H_
#define NAVCHAT_ENGINE_OPTIONS_H_

#include <string>

#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"
#include "navchat/v1/agents.pb.h"

namespace navchat::engine {

// Every option with its default filled in (N 1, ask every 4, 20 exchanges, 80 actions, horizon 5
// fixed, temperature 0.6, rollouts N, rule confidence); InvalidArgument naming the field when one is
// out of range. The NDH task asks no questions: max_exchanges 0, and branches or rollouts other than
// 1 are refused by name.
absl::StatusOr<v1::GameOptions> NormalizeGameOptions(const v1::GameOptions& options);

// "target", "last-qa", "all" (and "model" for HISTORY_UNSPECIFIED).
absl::StatusOr<v1::HistoryCondition> ParseHistoryCondition(absl::string_view name);
std::string HistoryConditionName(v1::HistoryCondition history);
// "confidence" (summed log-probability), "horizon-confidence" (summed over the whole horizon, a stop held
// for the actions it did not take), "mean-confidence", "progress".
absl::StatusOr<v1::BranchRule> ParseBranchRule(absl::string_view name);
std::string BranchRuleName(v1::BranchRule rule);
// "game", "ndh".
absl::StatusOr<v1::Task> ParseTask(absl::string_view name);
std::string TaskName(v1::Task task);
// "fixed", "next-question", "end".
absl::StatusOr<v1::Horizon> ParseHorizon(absl::string_view name);
std::string HorizonName(v1::Horizon horizon);

}  // namespace navchat::engine

#endif  // NAVCHAT_ENGINE_OPTIONS_H_
