#include "agents/local_agents.h"

#include "agents/rollout.h"

namespace navchat::agents {

v1::AgentInfo AgentInfoFor(absl::string_view kind, const std::string& policy, const std::string& questioner) {
  v1::AgentInfo info;
  info.set_kind(std::string(kind));
  info.set_policy(policy);
  info.set_questioner(questioner);
  info.set_model_version(ModelVersion(policy));
  info.set_build(BuildCommit());
  return info;
}

LocalNavigator::LocalNavigator(std::shared_ptr<const sim::World> world, std::unique_ptr<NavigatorAgent> navigator,
                               std::unique_ptr<SpeakerAgent> questioner, engine::SimulatorPort* sim,
                               engine::SimulatorPort* oracle, v1::AgentInfo info)
    : world_(std::move(world)), navigator_(std::move(navigator)), questioner_(std::move(questioner)), sim_(sim),
      oracle_(oracle), info_(std::move(info)) {}

absl::StatusOr<std::vector<engine::Utterance>> LocalNavigator::Ask(const engine::AskRequest& request) {
  return RunAsk(*questioner_, *world_, *sim_, request);
}

absl::StatusOr<engine::RolloutResult> LocalNavigator::Rollout(const engine::RolloutRequest& request) {
  return RunRollout(*navigator_, *world_, *sim_, oracle_, request);
}

absl::StatusOr<std::vector<engine::RolloutResult>> LocalNavigator::RolloutBatch(
    const std::vector<engine::RolloutRequest>& requests) {
  return RunRolloutBatch(*navigator_, *world_, *sim_, requests);
}

LocalGuide::LocalGuide(std::shared_ptr<const sim::World> world, std::unique_ptr<SpeakerAgent> guide,
                       engine::SimulatorPort* sim, v1::AgentInfo info)
    : world_(std::move(world)), guide_(std::move(guide)), sim_(sim), info_(std::move(info)) {}

absl::StatusOr<std::vector<engine::Utterance>> LocalGuide::Answer(const engine::AnswerRequest& request) {
  return RunAnswer(*guide_, *world_, *sim_, *sim_, request);
}

}  // namespace navchat::agents
