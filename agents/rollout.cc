#include "agents/rollout.h"

#include <exception>

#include "absl/strings/str_cat.h"
#include "rpc/status.h"
#include "engine/convert.h"
#include "simulator/nav_state.h"
#include "simulator/planner.h"

namespace navchat::agents {
namespace {


std::optional<History> HistoryOf(v1::HistoryCondition h) {
  switch (h) {
    case v1::HISTORY_TARGET: return History::kTarget;
    case v1::HISTORY_LAST_QA: return History::kLastQa;
    case v1::HISTORY_ALL: return History::kAllQa;
    default: return std::nullopt;
  }
}

// Runs `body`, turning a LibTorch (or any) exception into Internal: nothing throws across the agents'
// boundary.
template <typename T, typename Body>
absl::StatusOr<T> Guarded(absl::string_view what, Body body) {
  try {
    return body();
  } catch (const std::exception& e) {
    return absl::InternalError(absl::StrCat(what, ": ", e.what()));
  }
}

}  // namespace


absl::StatusOr<engine::RolloutResult> RunRollout(const NavigatorAgent& prototype, const sim::World& world,
                                                 engine::SimulatorPort& sim, engine::SimulatorPort* oracle,
                                                 const engine::RolloutRequest& request,
                                                 const std::function<bool()>& cancelled) {
  return Guarded<engine::RolloutResult>("Rollout", [&]() -> absl::StatusOr<engine::RolloutResult> {
    sim.Remember(request.session, request.session_state);
    absl::StatusOr<v1::Observation> obs = sim.Observe(request.session);
    if (!obs.ok()) return rpc::Annotate(obs.status(), "simulator");
    if (obs->stopped()) return absl::FailedPreconditionError(absl::StrCat("session ", request.session, " has stopped"));
    absl::StatusOr<sim::NavState> state = StateOf(world, *obs);
    if (!state.ok()) return state.status();
    EpisodeContext episode;
    episode.target = request.target;
    for (const engine::Turn& t : request.dialogue) episode.dialogue.push_back({t.speaker == engine::Speaker::kNavigator, t.text});
    episode.history = HistoryOf(request.history);
    std::unique_ptr<NavigatorAgent> agent = prototype.Clone();
    // The teacher's goal: the end of the planner view (the goal once it is within the view's hops, else
    // a node on the shortest path towards it), read again at every step; none when no goal is reachable.
    auto oracle_goal = [&]() -> absl::Status {
      oracle->Remember(request.session, sim.StateOf(request.session));
      absl::StatusOr<v1::PlannerViewResponse> view = oracle->PlannerView(request.session);
      if (!view.ok()) return rpc::Annotate(view.status(), "the teacher's planner view");
      episode.goal.clear();
      if (view->path_size() == 0) return absl::OkStatus();
      const std::optional<int> end = state->scene().Find(view->path(view->path_size() - 1));
      if (!end) return absl::InternalError("the planner view left the scene");
      episode.goal = {*end};
      return absl::OkStatus();
    };
    if (agent->oracle()) {
      if (oracle == nullptr) {
        return absl::FailedPreconditionError("the teacher needs the goal; start navchat-navigator with --oracle-token");
      }
      if (absl::Status st = oracle_goal(); !st.ok()) return st;
    }
    agent->Reset(episode);
    if (!request.state.empty()) {
      if (absl::Status st = agent->LoadState(request.state); !st.ok()) return absl::InvalidArgumentError(st.message());
    }
    agent->SetSampling(request.sample ? std::optional<uint64_t>(request.seed) : std::nullopt);
    engine::RolloutResult out;
    for (int k = 0; k < request.max_actions; ++k) {
      if (cancelled && cancelled()) return absl::CancelledError("cancelled by the caller");
      if (oracle != nullptr && agent->oracle() && k > 0) {
        if (absl::Status st = oracle_goal(); !st.ok()) return st;
        agent->Update(episode);
      }
      const NavStep step = agent->Act(*state);
      const v1::Action action = engine::ToProto(step.action);
      obs = sim.Act(request.session, action);
      if (!obs.ok()) return rpc::Annotate(obs.status(), "simulator");
      out.actions.push_back(action);
      out.log_probs.push_back(step.log_prob);
      out.observations.push_back(*obs);
      if (request.keep_state_after > 0 && k + 1 == request.keep_state_after) out.kept_state = agent->SaveState();
      if (obs->stopped()) break;
      state = StateOf(world, *obs);
      if (!state.ok()) return state.status();
    }
    out.stopped = obs->stopped();
    out.state = agent->SaveState();
    return out;
  });
}

absl::StatusOr<std::vector<engine::Utterance>> RunAsk(SpeakerAgent& questioner, const sim::World& world,
                                                      engine::SimulatorPort& sim, const engine::AskRequest& request) {
  return Guarded<std::vector<engine::Utterance>>("Ask", [&]() -> absl::StatusOr<std::vector<engine::Utterance>> {
    sim.Remember(request.session, request.session_state);
    absl::StatusOr<v1::Observation> obs = sim.Observe(request.session);
    if (!obs.ok()) return rpc::Annotate(obs.status(), "simulator");
    absl::StatusOr<sim::NavState> state = StateOf(world, *obs);
    if (!state.ok()) return state.status();
    std::vector<engine::Utterance> out;
    for (const Utterance& u : questioner.Ask(state->scene(), state->viewpoint(), state->view_index(), request.target,
                                             request.turn, {request.n, request.temperature, request.seed})) {
      out.push_back({u.text, u.log_prob});
    }
    return out;
  });
}

absl::StatusOr<std::vector<engine::Utterance>> RunAnswer(SpeakerAgent& guide, const sim::World& world,
                                                         engine::SimulatorPort& caller, engine::SimulatorPort& guide_view,
                                                         const engine::AnswerRequest& request) {
  return Guarded<std::vector<engine::Utterance>>("Answer", [&]() -> absl::StatusOr<std::vector<engine::Utterance>> {
    caller.Remember(request.session, request.session_state);
    guide_view.Remember(request.session, request.session_state);
    absl::StatusOr<engine::GuideSituation> at = engine::ObserveForGuide(world, caller, guide_view, request.session);
    if (!at.ok()) return at.status();
    const sim::NavState* state = &at->state;
    std::vector<int>& path = at->path;
    // No reachable goal: the guide answers from where the navigator stands, knowing of no goal.
    std::vector<int> ends;
    if (path.empty()) {
      path.push_back(state->viewpoint());
    } else if (path.size() <= static_cast<size_t>(sim::kPlannerHops)) {
      // A path shorter than the view's reach ends at the goal; a full one says only where to go.
      ends.push_back(path.back());
    }
    std::vector<engine::Utterance> out;
    for (const Utterance& u : guide.Answer(state->scene(), state->viewpoint(), state->heading(), path, request.target,
                                           ends, request.question, {request.n, request.temperature, request.seed})) {
      out.push_back({u.text, u.log_prob});
    }
    return out;
  });
}

}  // namespace navchat::agents
