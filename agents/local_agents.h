// Registry agents as the engine's ports, in-process: a game (or the RMM trainer) plays them with no
// agent server between. Thread-safe as the agents are (clones per rollout).
#ifndef NAVCHAT_AGENTS_LOCAL_AGENTS_H_
#define NAVCHAT_AGENTS_LOCAL_AGENTS_H_

#include <memory>
#include <string>

#include "agents/registry.h"
#include "engine/ports.h"
#include "simulator/world.h"

namespace navchat::agents {

// Describe's answer for an agent made from registry specs.
v1::AgentInfo AgentInfoFor(absl::string_view kind, const std::string& policy, const std::string& questioner = "");

class LocalNavigator final : public engine::NavigatorPort {
 public:
  // `sim` acts on the sessions; `oracle` (may be null) reads the planner view the teacher follows.
  // Neither is owned.
  LocalNavigator(std::shared_ptr<const sim::World> world, std::unique_ptr<NavigatorAgent> navigator,
                 std::unique_ptr<SpeakerAgent> questioner, engine::SimulatorPort* sim, engine::SimulatorPort* oracle,
                 v1::AgentInfo info);
  absl::StatusOr<v1::AgentInfo> Describe() override { return info_; }
  absl::StatusOr<std::vector<engine::Utterance>> Ask(const engine::AskRequest& request) override;
  absl::StatusOr<engine::RolloutResult> Rollout(const engine::RolloutRequest& request) override;
  absl::StatusOr<std::vector<engine::RolloutResult>> RolloutBatch(const std::vector<engine::RolloutRequest>& requests) override;

 private:
  std::shared_ptr<const sim::World> world_;
  std::unique_ptr<NavigatorAgent> navigator_;
  std::unique_ptr<SpeakerAgent> questioner_;
  engine::SimulatorPort* sim_;
  engine::SimulatorPort* oracle_;
  v1::AgentInfo info_;
};

class LocalGuide final : public engine::GuidePort {
 public:
  // `sim` observes sessions and reads their planner view (not owned).
  LocalGuide(std::shared_ptr<const sim::World> world, std::unique_ptr<SpeakerAgent> guide, engine::SimulatorPort* sim,
             v1::AgentInfo info);
  absl::StatusOr<v1::AgentInfo> Describe() override { return info_; }
  absl::StatusOr<std::vector<engine::Utterance>> Answer(const engine::AnswerRequest& request) override;

 private:
  std::shared_ptr<const sim::World> world_;
  std::unique_ptr<SpeakerAgent> guide_;
  engine::SimulatorPort* sim_;
  v1::AgentInfo info_;
};

}  // namespace navchat::agents

#endif  // NAVCHAT_AGENTS_LOCAL_AGENTS_H_
