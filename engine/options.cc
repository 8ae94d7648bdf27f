#include "engine/options.h"

#include "absl/strings/str_cat.h"

namespace navchat::engine {

absl::StatusOr<v1::GameOptions> NormalizeGameOptions(const v1::GameOptions& in) {
  v1::GameOptions o = in;
  if (o.branches() == 0) o.set_branches(1);
  if (o.ask_every() == 0) o.set_ask_every(4);
  if (o.max_exchanges() == 0) o.set_max_exchanges(20);
  if (o.max_actions() == 0) o.set_max_actions(80);
  if (o.horizon_actions() == 0) o.set_horizon_actions(5);
  if (o.temperature() == 0) o.set_temperature(0.6);
  if (o.rollouts() == 0) o.set_rollouts(o.branches());
  if (o.rule() == v1::BRANCH_RULE_UNSPECIFIED) o.set_rule(v1::BRANCH_RULE_CONFIDENCE);
  auto range = [](absl::string_view field, int v, int lo, int hi) -> absl::Status {
    if (v < lo || v > hi) {
      return absl::InvalidArgumentError(absl::StrCat("options.", field, ": ", v, ", expected ", lo, "..", hi));
    }
    return absl::OkStatus();
  };
  for (absl::Status st : {range("branches", o.branches(), 1, 4), range("rollouts", o.rollouts(), 1, 4),
                          range("ask_every", o.ask_every(), 1, 80), range("max_exchanges", o.max_exchanges(), 0, 40),
                          range("max_actions", o.max_actions(), 1, 80), range("horizon_actions", o.horizon_actions(), 1, 80),
                          range("budget", o.budget(), 0, 1 << 20)}) {
    if (!st.ok()) return st;
  }
  if (o.branches() * o.branches() * o.rollouts() > 64) {
    return absl::InvalidArgumentError(absl::StrCat("options: branches^2 * rollouts = ",
                                                   o.branches() * o.branches() * o.rollouts(), ", at most 64"));
  }
  if (!(o.branch_entropy() >= 0 && o.branch_entropy() <= 10)) {  // NaN fails both
    return absl::InvalidArgumentError(absl::StrCat("options.branch_entropy: ", o.branch_entropy(), ", expected 0..10 nats"));
  }
  if (o.temperature() < 0 || o.temperature() > 10) {
    return absl::InvalidArgumentError(absl::StrCat("options.temperature: ", o.temperature(), ", expected 0..10"));
  }
  if (!v1::BranchRule_IsValid(o.rule())) return absl::InvalidArgumentError(absl::StrCat("options.rule: ", o.rule(), " is not a rule"));
  if (!v1::Horizon_IsValid(o.horizon())) {
    return absl::InvalidArgumentError(absl::StrCat("options.horizon: ", o.horizon(), " is not a horizon"));
  }
  if (!v1::HistoryCondition_IsValid(o.history())) {
    return absl::InvalidArgumentError(absl::StrCat("options.history: ", o.history(), " is not a condition"));
  }
  if (!v1::Task_IsValid(o.task())) return absl::InvalidArgumentError(absl::StrCat("options.task: ", o.task(), " is not a task"));
  if (o.task() == v1::TASK_NDH) {
    // NDH hands the navigator the instance's human dialogue and never asks: there is no question to
    // branch at.
    if (o.branches() != 1 || o.rollouts() != 1) {
      return absl::InvalidArgumentError(absl::StrCat("options.", o.branches() != 1 ? "branches: " : "rollouts: ",
                                                     o.branches() != 1 ? o.branches() : o.rollouts(),
                                                     ", the NDH task asks no questions (1)"));
    }
    o.set_max_exchanges(0);
  }
  return o;
}

absl::StatusOr<v1::Task> ParseTask(absl::string_view name) {
  if (name == "game") return v1::TASK_UNSPECIFIED;
  if (name == "ndh") return v1::TASK_NDH;
  return absl::InvalidArgumentError(absl::StrCat("task '", name, "': expected game or ndh"));
}

std::string TaskName(v1::Task task) { return task == v1::TASK_NDH ? "ndh" : "game"; }

absl::StatusOr<v1::HistoryCondition> ParseHistoryCondition(absl::string_view name) {
  if (name == "target") return v1::HISTORY_TARGET;
  if (name == "last-qa") return v1::HISTORY_LAST_QA;
  if (name == "all") return v1::HISTORY_ALL;
  return absl::InvalidArgumentError(absl::StrCat("history '", name, "': expected target, last-qa or all"));
}

std::string HistoryConditionName(v1::HistoryCondition h) {
  switch (h) {
    case v1::HISTORY_TARGET: return "target";
    case v1::HISTORY_LAST_QA: return "last-qa";
    case v1::HISTORY_ALL: return "all";
    default: return "model";
  }
}

absl::StatusOr<v1::BranchRule> ParseBranchRule(absl::string_view name) {
  if (name == "confidence") return v1::BRANCH_RULE_CONFIDENCE;
  if (name == "mean-confidence") return v1::BRANCH_RULE_MEAN_CONFIDENCE;
  if (name == "horizon-confidence") return v1::BRANCH_RULE_HORIZON_CONFIDENCE;
  if (name == "progress") return v1::BRANCH_RULE_PROGRESS;
  return absl::InvalidArgumentError(
      absl::StrCat("rule '", name, "': expected confidence, horizon-confidence, mean-confidence or progress"));
}

std::string BranchRuleName(v1::BranchRule rule) {
  switch (rule) {
    case v1::BRANCH_RULE_UNSPECIFIED:
    case v1::BRANCH_RULE_CONFIDENCE: return "confidence";
    case v1::BRANCH_RULE_MEAN_CONFIDENCE: return "mean-confidence";
    case v1::BRANCH_RULE_HORIZON_CONFIDENCE: return "horizon-confidence";
    case v1::BRANCH_RULE_PROGRESS: return "progress";
    default: return absl::StrCat("rule-", static_cast<int>(rule));
  }
}

absl::StatusOr<v1::Horizon> ParseHorizon(absl::string_view name) {
  if (name == "fixed") return v1::HORIZON_UNSPECIFIED;
  if (name == "next-question") return v1::HORIZON_NEXT_QUESTION;
  if (name == "end") return v1::HORIZON_END;
  return absl::InvalidArgumentError(absl::StrCat("horizon '", name, "': expected fixed, next-question or end"));
}

std::string HorizonName(v1::Horizon horizon) {
  switch (horizon) {
    case v1::HORIZON_NEXT_QUESTION: return "next-question";
    case v1::HORIZON_END: return "end";
    default: return "fixed";
  }
}

}  // namespace navchat::engine
