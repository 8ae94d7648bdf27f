// What a navigator or guide agent does for one call, over the engine's simulator port: the one
// rollout loop, asking and answering. The agent servers run them over gRPC ports with their callers'
// credentials; agents/local_agents.h runs them in-process. LibTorch errors come back as Internal.
#ifndef NAVCHAT_AGENTS_ROLLOUT_H_
#define NAVCHAT_AGENTS_ROLLOUT_H_

#include <functional>
#include <vector>

#include "absl/status/statusor.h"
#include "agents/registry.h"
#include "engine/convert.h"
#include "engine/ports.h"
#include "simulator/world.h"

namespace navchat::agents {

using engine::StateOf;  // engine/convert.h

// Up to request.max_actions actions of a fresh clone of `prototype` on request.session, acting through
// `sim`; fewer when it stops. An oracle agent (the teacher) follows the planner view read through
// `oracle` at every step (and stops where no goal is reachable); FailedPrecondition when it has none.
// `cancelled` is polled between steps. FailedPrecondition when the session has stopped.
absl::StatusOr<engine::RolloutResult> RunRollout(const NavigatorAgent& prototype, const sim::World& world,
                                                 engine::SimulatorPort& sim, engine::SimulatorPort* oracle,
                                                 const engine::RolloutRequest& request,
                                                 const std::function<bool()>& cancelled = nullptr);

// RunRollout for the rollouts of one RMM step at once, as their caller's one call (RolloutBatch): their
// sessions observed, the agents reset together (ResetAll: one encoding batch of their distinct
// histories), then stepped in lockstep (ActAll: one decoder batch a step) with one ActBatch on `sim` a
// step. Results as RunRollout's for each, in order (to float rounding); an error names the rollout.
// Unimplemented for an agent that does not batch (NavigatorAgent::batches: rules, the teacher, a learned
// navigator without a step batcher): its caller sends each as a Rollout.
absl::StatusOr<std::vector<engine::RolloutResult>> RunRolloutBatch(const NavigatorAgent& prototype, const sim::World& world,
                                                                   engine::SimulatorPort& sim,
                                                                   const std::vector<engine::RolloutRequest>& requests,
                                                                   const std::function<bool()>& cancelled = nullptr);

// The questioner's questions at the session's view.
absl::StatusOr<std::vector<engine::Utterance>> RunAsk(SpeakerAgent& questioner, const sim::World& world,
                                                      engine::SimulatorPort& sim, const engine::AskRequest& request);

// The guide's answers: the session is observed through `caller` (so the caller must be able to see it)
// and the planner view read through `guide`. A session with no reachable goal is answered from where
// it stands, with no path.
absl::StatusOr<std::vector<engine::Utterance>> RunAnswer(SpeakerAgent& guide, const sim::World& world,
                                                         engine::SimulatorPort& caller, engine::SimulatorPort& guide_view,
                                                         const engine::AnswerRequest& request);

}  // namespace navchat::agents

#endif  // NAVCHAT_AGENTS_ROLLOUT_H_
