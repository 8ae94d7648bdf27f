// Agents behind one interface each, made by name: navigators (learned, shortest-path teacher, random,
// forward-only), questioners and guides (learned speaker, scripted). Used in-process by the agent
// servers and the coordinator; `AgentConformanceTest` runs every registered agent through one suite.
#ifndef NAVCHAT_AGENTS_REGISTRY_H_
#define NAVCHAT_AGENTS_REGISTRY_H_

#include <memory>
#include <span>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "agents/tokenizer.h"
#include "simulator/features.h"
#include "simulator/nav_state.h"

namespace navchat::agents {

// What a navigator knows of its episode. `goal` is filled only for privileged baselines (the teacher).
struct EpisodeContext {
  std::string target;
  std::vector<Turn> dialogue;  // the turns so far
  std::vector<int> goal;       // oracle information: empty for everyone but the teacher
};

class NavigatorAgent {
 public:
  virtual ~NavigatorAgent() = default;
  virtual std::string name() const = 0;
  // A new episode, or new dialogue within it (the history is re-encoded; the recurrent state goes on).
  virtual void Reset(const EpisodeContext& context) = 0;
  virtual void Update(const EpisodeContext& context) = 0;
  // The next action at `state`; never forward when nothing is navigable in view.
  virtual sim::Action Act(const sim::NavState& state) = 0;
};

class SpeakerAgent {
 public:
  virtual ~SpeakerAgent() = default;
  virtual std::string name() const = 0;
  // The questioner's question at a view.
  virtual std::string Ask(const sim::Scene& scene, int viewpoint, int view_index, absl::string_view target, int turn) = 0;
  // The guide's answer from the planner path (its first node the viewpoint).
  virtual std::string Answer(const sim::Scene& scene, int viewpoint, double heading, std::span<const int> path,
                             absl::string_view target, std::span<const int> end_viewpoints, absl::string_view question) = 0;
};

// "teacher", "random", "forward", or "learned:<checkpoint folder>" (with `features`); `seed` drives
// randomness. InvalidArgument naming the spec when unknown; the checkpoint's errors otherwise.
absl::StatusOr<std::unique_ptr<NavigatorAgent>> MakeNavigator(const std::string& spec,
                                                              std::shared_ptr<const sim::FeatureStore> features,
                                                              uint64_t seed = 1);
// "scripted" or "learned:<checkpoint folder>" (greedy decoding).
absl::StatusOr<std::unique_ptr<SpeakerAgent>> MakeSpeaker(const std::string& spec,
                                                          std::shared_ptr<const sim::FeatureStore> features,
                                                          uint64_t seed = 1);

}  // namespace navchat::agents

#endif  // NAVCHAT_AGENTS_REGISTRY_H_
