#include "agents/rollout.h"

#include <exception>
#include <map>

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
      if (request.next_entropy && step.entropy) out.entropies.push_back(*step.entropy);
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
    if (request.next_entropy && !out.stopped) {
      NavigatorAgent* const one = agent.get();
      const sim::NavState* const at = &*state;
      out.next_entropy = agent->NextEntropies({&one, 1}, {&at, 1})[0];
    }
    out.state = agent->SaveState();
    return out;
  });
}

absl::StatusOr<std::vector<engine::RolloutResult>> RunRolloutBatch(const NavigatorAgent& prototype, const sim::World& world,
                                                                   engine::SimulatorPort& sim,
                                                                   const std::vector<engine::RolloutRequest>& requests,
                                                                   const std::function<bool()>& cancelled) {
  using Results = std::vector<engine::RolloutResult>;
  if (!prototype.batches() || prototype.oracle()) {
    return absl::UnimplementedError("RolloutBatch: this navigator runs its rollouts one by one (a rule, or no step "
                                    "batcher: --max-batch <= 1); send each as a Rollout");
  }
  // Its errors, named by rollout; an UNIMPLEMENTED from below (a simulator without ActBatch) is not
  // this call's own, which would tell the caller to replay every rollout one by one.
  auto own = [](const absl::Status& st) {
    return st.code() == absl::StatusCode::kUnimplemented ? absl::InternalError(st.message()) : st;
  };
  auto named = [&](size_t i, const absl::Status& st) { return rpc::Annotate(own(st), absl::StrCat("rollouts[", i, "]")); };
  std::map<std::string, size_t> seen;
  for (size_t i = 0; i < requests.size(); ++i) {
    const auto [at, added] = seen.try_emplace(requests[i].session, i);
    if (!added) {
      return absl::InvalidArgumentError(absl::StrCat("rollouts[", i, "]: session ", requests[i].session,
                                                     " is also rollouts[", at->second, "]'s"));
    }
  }
  return Guarded<Results>("RolloutBatch", [&]() -> absl::StatusOr<Results> {
    const size_t n = requests.size();
    std::vector<std::unique_ptr<NavigatorAgent>> agents;
    std::vector<NavigatorAgent*> raw;
    std::vector<EpisodeContext> episodes(n);
    std::vector<sim::NavState> states;
    states.reserve(n);
    for (size_t i = 0; i < n; ++i) {
      const engine::RolloutRequest& request = requests[i];
      sim.Remember(request.session, request.session_state);
      absl::StatusOr<v1::Observation> obs = sim.Observe(request.session);
      if (!obs.ok()) return named(i, rpc::Annotate(obs.status(), "simulator"));
      if (obs->stopped()) return named(i, absl::FailedPreconditionError(absl::StrCat("session ", request.session, " has stopped")));
      absl::StatusOr<sim::NavState> state = StateOf(world, *obs);
      if (!state.ok()) return named(i, state.status());
      states.push_back(*std::move(state));
      episodes[i].target = request.target;
      for (const engine::Turn& t : request.dialogue) {
        episodes[i].dialogue.push_back({t.speaker == engine::Speaker::kNavigator, t.text});
      }
      episodes[i].history = HistoryOf(request.history);
      agents.push_back(prototype.Clone());
      raw.push_back(agents.back().get());
    }
    prototype.ResetAll(raw, episodes);
    for (size_t i = 0; i < n; ++i) {
      if (!requests[i].state.empty()) {
        if (absl::Status st = agents[i]->LoadState(requests[i].state); !st.ok()) {
          return named(i, absl::InvalidArgumentError(st.message()));
        }
      }
      agents[i]->SetSampling(requests[i].sample ? std::optional<uint64_t>(requests[i].seed) : std::nullopt);
    }
    Results out(n);
    std::vector<bool> done(n, false);
    for (int k = 0;; ++k) {
      std::vector<size_t> live;
      for (size_t i = 0; i < n; ++i) {
        if (!done[i] && k < requests[i].max_actions) live.push_back(i);
      }
      if (live.empty()) break;
      if (cancelled && cancelled()) return absl::CancelledError("cancelled by the caller");
      std::vector<NavigatorAgent*> acting;
      std::vector<const sim::NavState*> at;
      for (size_t i : live) {
        acting.push_back(raw[i]);
        at.push_back(&states[i]);
      }
      const std::vector<NavStep> steps = prototype.ActAll(acting, at);
      std::vector<engine::SimulatorPort::SessionAction> acts;
      for (size_t j = 0; j < live.size(); ++j) acts.push_back({requests[live[j]].session, engine::ToProto(steps[j].action)});
      absl::StatusOr<std::vector<absl::StatusOr<v1::Observation>>> observed = sim.ActBatch(acts);
      if (!observed.ok()) return rpc::Annotate(own(observed.status()), "simulator ActBatch");
      if (observed->size() != live.size()) {
        return absl::InternalError(absl::StrCat("simulator ActBatch: ", observed->size(), " results for ", live.size(), " acts"));
      }
      for (size_t j = 0; j < live.size(); ++j) {
        const size_t i = live[j];
        absl::StatusOr<v1::Observation>& obs = (*observed)[j];
        if (!obs.ok()) return named(i, rpc::Annotate(obs.status(), "simulator"));
        engine::RolloutResult& r = out[i];
        r.actions.push_back(acts[j].action);
        r.log_probs.push_back(steps[j].log_prob);
        if (requests[i].next_entropy && steps[j].entropy) r.entropies.push_back(*steps[j].entropy);
        r.observations.push_back(*obs);
        if (requests[i].keep_state_after > 0 && k + 1 == requests[i].keep_state_after) r.kept_state = agents[i]->SaveState();
        if (obs->stopped()) {
          done[i] = true;
          continue;
        }
        absl::StatusOr<sim::NavState> state = StateOf(world, *obs);
        if (!state.ok()) return named(i, state.status());
        states[i] = *std::move(state);
      }
    }
    std::vector<NavigatorAgent*> open;
    std::vector<const sim::NavState*> open_at;
    std::vector<size_t> open_index;
    for (size_t i = 0; i < n; ++i) {
      out[i].stopped = done[i];
      if (requests[i].next_entropy && !done[i]) {
        open.push_back(raw[i]);
        open_at.push_back(&states[i]);
        open_index.push_back(i);
      }
    }
    if (!open.empty()) {
      const std::vector<std::optional<double>> next = prototype.NextEntropies(open, open_at);
      for (size_t j = 0; j < open.size(); ++j) out[open_index[j]].next_entropy = next[j];
    }
    for (size_t i = 0; i < n; ++i) out[i].state = agents[i]->SaveState();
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
