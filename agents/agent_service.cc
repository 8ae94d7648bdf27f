#include "agents/agent_service.h"

#include <spdlog/spdlog.h>

#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "clients/sim_client.h"
#include "server/grpc_status.h"
#include "server/serve.h"
#include "simulator/nav_state.h"
#include "simulator/planner.h"

namespace navchat::agents {
namespace {

grpc::Status Invalid(const std::string& message) { return {grpc::StatusCode::INVALID_ARGUMENT, message}; }

// The caller's bearer token, which the agent presents to the simulator.
absl::StatusOr<std::string> CallerToken(const grpc::ServerContext* context, absl::string_view rpc) {
  return server::BearerToken(context, rpc, "the agent reaches the simulator with its caller's credential");
}

// A simulator error as this call's, saying where it came from.
grpc::Status FromSimulator(absl::string_view rpc, const absl::Status& status) {
  return server::ToGrpc(absl::Status(status.code(), absl::StrCat(rpc, ": simulator: ", status.message())));
}

grpc::Status CheckText(absl::string_view field, const std::string& text, const AgentLimits& limits, bool required) {
  if (required && text.empty()) return Invalid(absl::StrCat(field, ": empty"));
  if (static_cast<int>(text.size()) > limits.max_text_bytes) {
    return {grpc::StatusCode::RESOURCE_EXHAUSTED,
            absl::StrCat(field, ": ", text.size(), " bytes, at most ", limits.max_text_bytes)};
  }
  return grpc::Status::OK;
}

grpc::Status CheckCount(absl::string_view rpc, int n, const AgentLimits& limits) {
  if (n < 0 || n > limits.max_utterances) {
    return Invalid(absl::StrCat(rpc, ": n = ", n, ", expected 0..", limits.max_utterances));
  }
  return grpc::Status::OK;
}

// The NavState an observation describes, in this process's copy of the world.
absl::StatusOr<sim::NavState> StateOf(const sim::World& world, const v1::Observation& o) {
  const sim::Scene* scene = world.Find(o.scan());
  if (scene == nullptr) {
    return absl::FailedPreconditionError(absl::StrCat("scan ", o.scan(), " is not in this agent's world (--data)"));
  }
  const std::optional<int> vp = scene->Find(o.viewpoint());
  if (!vp) return absl::FailedPreconditionError(absl::StrCat("viewpoint ", o.viewpoint(), " is not in scan ", o.scan()));
  return sim::NavState::Restore(scene, *vp, o.view_index() % sim::kHeadingSteps, o.view_index() / sim::kHeadingSteps,
                                o.steps(), o.stopped());
}

v1::AgentInfo Info(absl::string_view kind, const std::string& policy, const std::string& questioner) {
  v1::AgentInfo info;
  info.set_kind(std::string(kind));
  info.set_policy(policy);
  info.set_questioner(questioner);
  info.set_model_version(ModelVersion(policy));
  info.set_build(BuildCommit());
  return info;
}

SpeakOptions Speak(int n, double temperature, uint64_t seed) {
  return {.n = std::max(1, n), .temperature = temperature > 0 ? temperature : 0.6, .seed = seed};
}

void Add(google::protobuf::RepeatedPtrField<v1::Utterance>* out, const std::vector<Utterance>& utterances) {
  for (const Utterance& u : utterances) {
    v1::Utterance* p = out->Add();
    p->set_text(u.text);
    p->set_log_prob(u.log_prob);
  }
}

}  // namespace

NavigatorService::NavigatorService(std::shared_ptr<const sim::World> world, std::unique_ptr<NavigatorAgent> navigator,
                                   std::unique_ptr<SpeakerAgent> questioner, std::shared_ptr<grpc::Channel> simulator,
                                   Options options)
    : world_(std::move(world)), navigator_(std::move(navigator)), questioner_(std::move(questioner)),
      simulator_(std::move(simulator)), options_(std::move(options)),
      info_(Info("navigator", options_.policy, options_.questioner)) {}

grpc::Status NavigatorService::Describe(grpc::ServerContext*, const v1::DescribeRequest*, v1::AgentInfo* info) {
  *info = info_;
  return grpc::Status::OK;
}

grpc::Status NavigatorService::Ask(grpc::ServerContext* context, const v1::AskRequest* request,
                                   v1::AskResponse* response) {
  const AgentLimits& limits = options_.limits;
  if (request->session_id().empty()) return Invalid("Ask: session_id: empty");
  if (grpc::Status st = CheckText("Ask: target", request->target(), limits, true); !st.ok()) return st;
  if (grpc::Status st = CheckCount("Ask", request->n(), limits); !st.ok()) return st;
  absl::StatusOr<std::string> token = CallerToken(context, "Ask");
  if (!token.ok()) return server::ToGrpc(token.status());
  clients::SimClient sim(simulator_, *token, limits.sim_deadline);
  absl::StatusOr<v1::Observation> obs = sim.Observe(request->session_id());
  if (!obs.ok()) return FromSimulator("Ask", obs.status());
  absl::StatusOr<sim::NavState> state = StateOf(*world_, *obs);
  if (!state.ok()) return FromSimulator("Ask", state.status());
  Add(response->mutable_questions(),
      questioner_->Ask(state->scene(), state->viewpoint(), state->view_index(), request->target(), request->turn(),
                       Speak(request->n(), request->temperature(), request->seed())));
  return grpc::Status::OK;
}

grpc::Status NavigatorService::Rollout(grpc::ServerContext* context, const v1::RolloutRequest* request,
                                       v1::RolloutResponse* response) {
  const AgentLimits& limits = options_.limits;
  if (request->session_id().empty()) return Invalid("Rollout: session_id: empty");
  if (request->max_actions() < 1 || request->max_actions() > limits.max_actions) {
    return Invalid(absl::StrCat("Rollout: max_actions = ", request->max_actions(), ", expected 1..", limits.max_actions));
  }
  if (grpc::Status st = CheckText("Rollout: target", request->target(), limits, true); !st.ok()) return st;
  if (request->dialogue_size() > limits.max_turns) {
    return {grpc::StatusCode::RESOURCE_EXHAUSTED,
            absl::StrCat("Rollout: dialogue: ", request->dialogue_size(), " turns, at most ", limits.max_turns)};
  }
  EpisodeContext episode;
  episode.target = request->target();
  for (int i = 0; i < request->dialogue_size(); ++i) {
    const v1::DialogTurn& t = request->dialogue(i);
    if (t.speaker() != "navigator" && t.speaker() != "guide") {
      return Invalid(absl::StrCat("Rollout: dialogue[", i, "].speaker: '", t.speaker(), "', expected navigator or guide"));
    }
    if (grpc::Status st = CheckText(absl::StrCat("Rollout: dialogue[", i, "].message"), t.message(), limits, false);
        !st.ok()) {
      return st;
    }
    episode.dialogue.push_back({t.speaker() == "navigator", t.message()});
  }
  switch (request->history()) {
    case v1::HISTORY_UNSPECIFIED: break;
    case v1::HISTORY_TARGET: episode.history = History::kTarget; break;
    case v1::HISTORY_LAST_QA: episode.history = History::kLastQa; break;
    case v1::HISTORY_ALL: episode.history = History::kAllQa; break;
    default: return Invalid(absl::StrCat("Rollout: history: ", static_cast<int>(request->history()), " is not a condition"));
  }
  absl::StatusOr<std::string> token = CallerToken(context, "Rollout");
  if (!token.ok()) return server::ToGrpc(token.status());
  clients::SimClient sim(simulator_, *token, limits.sim_deadline);
  absl::StatusOr<v1::Observation> obs = sim.Observe(request->session_id());
  if (!obs.ok()) return FromSimulator("Rollout", obs.status());
  if (obs->stopped()) {
    return {grpc::StatusCode::FAILED_PRECONDITION, absl::StrCat("Rollout: session ", request->session_id(), " has stopped")};
  }
  std::unique_ptr<NavigatorAgent> agent = navigator_->Clone();
  std::unique_ptr<clients::SimClient> oracle;
  // The teacher's goal: the end of the planner view (the goal once it is within the view's hops, else a
  // node on the shortest path towards it), read again at every step.
  auto oracle_goal = [&](absl::StatusOr<sim::NavState>& state) -> grpc::Status {
    absl::StatusOr<v1::PlannerViewResponse> view = oracle->PlannerView(request->session_id());
    if (!view.ok()) return FromSimulator("Rollout: the teacher's planner view", view.status());
    const std::optional<int> end = state->scene().Find(view->path(view->path_size() - 1));
    if (!end) return {grpc::StatusCode::INTERNAL, "Rollout: the planner view left the scene"};
    episode.goal = {*end};
    return grpc::Status::OK;
  };
  absl::StatusOr<sim::NavState> state = StateOf(*world_, *obs);
  if (!state.ok()) return FromSimulator("Rollout", state.status());
  if (agent->oracle()) {
    if (options_.oracle_token.empty()) {
      return {grpc::StatusCode::FAILED_PRECONDITION,
              "Rollout: the teacher needs the goal; start navchat-navigator with --oracle-token"};
    }
    oracle = std::make_unique<clients::SimClient>(simulator_, options_.oracle_token, limits.sim_deadline);
    if (grpc::Status st = oracle_goal(state); !st.ok()) return st;
  }
  agent->Reset(episode);
  if (!request->state().empty()) {
    if (absl::Status st = agent->LoadState(request->state()); !st.ok()) {
      return Invalid(absl::StrCat("Rollout: ", st.message()));
    }
  }
  for (int k = 0; k < request->max_actions(); ++k) {
    if (context->IsCancelled()) return {grpc::StatusCode::CANCELLED, "Rollout: cancelled by the caller"};
    if (oracle && k > 0) {
      if (grpc::Status st = oracle_goal(state); !st.ok()) return st;
      agent->Update(episode);
    }
    const NavStep step = agent->Act(*state);
    obs = sim.Act(request->session_id(), static_cast<v1::Action>(static_cast<int>(step.action) + 1));
    if (!obs.ok()) return FromSimulator("Rollout", obs.status());
    response->add_actions(static_cast<v1::Action>(static_cast<int>(step.action) + 1));
    response->add_log_probs(step.log_prob);
    *response->add_observations() = *obs;
    if (obs->stopped()) break;
    state = StateOf(*world_, *obs);
    if (!state.ok()) return FromSimulator("Rollout", state.status());
  }
  response->set_stopped(obs->stopped());
  response->set_state(agent->SaveState());
  return grpc::Status::OK;
}

GuideService::GuideService(std::shared_ptr<const sim::World> world, std::unique_ptr<SpeakerAgent> guide,
                           std::shared_ptr<grpc::Channel> simulator, Options options)
    : world_(std::move(world)), guide_(std::move(guide)), simulator_(std::move(simulator)),
      options_(std::move(options)), info_(Info("guide", options_.policy, "")) {}

grpc::Status GuideService::Describe(grpc::ServerContext*, const v1::DescribeRequest*, v1::AgentInfo* info) {
  *info = info_;
  return grpc::Status::OK;
}

grpc::Status GuideService::Answer(grpc::ServerContext* context, const v1::AnswerRequest* request,
                                  v1::AnswerResponse* response) {
  const AgentLimits& limits = options_.limits;
  if (request->session_id().empty()) return Invalid("Answer: session_id: empty");
  if (grpc::Status st = CheckText("Answer: question", request->question(), limits, true); !st.ok()) return st;
  if (grpc::Status st = CheckText("Answer: target", request->target(), limits, true); !st.ok()) return st;
  if (grpc::Status st = CheckCount("Answer", request->n(), limits); !st.ok()) return st;
  absl::StatusOr<std::string> token = CallerToken(context, "Answer");
  if (!token.ok()) return server::ToGrpc(token.status());
  // The caller must be able to see the session itself (its owner, or an admin).
  clients::SimClient caller(simulator_, *token, limits.sim_deadline);
  absl::StatusOr<v1::Observation> obs = caller.Observe(request->session_id());
  if (!obs.ok()) return FromSimulator("Answer: the caller's session", obs.status());
  clients::SimClient own(simulator_, options_.token, limits.sim_deadline);
  absl::StatusOr<v1::PlannerViewResponse> view = own.PlannerView(request->session_id());
  if (!view.ok()) return FromSimulator("Answer: the guide's planner view", view.status());
  absl::StatusOr<sim::NavState> state = StateOf(*world_, *obs);
  if (!state.ok()) return FromSimulator("Answer", state.status());
  std::vector<int> path;
  for (const std::string& id : view->path()) {
    const std::optional<int> v = state->scene().Find(id);
    if (!v) return {grpc::StatusCode::INTERNAL, absl::StrCat("Answer: planner view viewpoint ", id, " not in the scene")};
    path.push_back(*v);
  }
  // A path shorter than the view's reach ends at the goal; a full one says only where to go.
  std::vector<int> ends;
  if (path.size() <= static_cast<size_t>(sim::kPlannerHops)) ends.push_back(path.back());
  Add(response->mutable_answers(),
      guide_->Answer(state->scene(), state->viewpoint(), state->heading(), path, request->target(), ends,
                     request->question(), Speak(request->n(), request->temperature(), request->seed())));
  return grpc::Status::OK;
}

}  // namespace navchat::agents
