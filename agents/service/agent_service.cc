#include "agents/service/agent_service.h"

#include <cmath>

#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "agents/local_agents.h"
#include "agents/rollout.h"
#include "engine/convert.h"
#include "engine/grpc_ports.h"
#include "rpc/serve.h"
#include "rpc/status.h"

namespace navchat::agents::service {
namespace {

grpc::Status Invalid(const std::string& message) { return {grpc::StatusCode::INVALID_ARGUMENT, message}; }

// The caller's bearer token, which the agent presents to the simulator.
absl::StatusOr<std::string> CallerToken(const grpc::ServerContext* context, absl::string_view rpc) {
  return rpc::BearerToken(context, rpc, "the agent reaches the simulator with its caller's credential");
}

// An error of the call, saying which RPC it was.
grpc::Status Failed(absl::string_view rpc, const absl::Status& status) { return rpc::ToGrpc(rpc::Annotate(status, rpc)); }

grpc::Status CheckText(absl::string_view field, const std::string& text, const AgentLimits& limits, bool required) {
  if (required && text.empty()) return Invalid(absl::StrCat(field, ": empty"));
  if (static_cast<int>(text.size()) > limits.max_text_bytes) {
    return {grpc::StatusCode::RESOURCE_EXHAUSTED,
            absl::StrCat(field, ": ", text.size(), " bytes, at most ", limits.max_text_bytes)};
  }
  return grpc::Status::OK;
}

grpc::Status CheckDialogue(absl::string_view rpc, const google::protobuf::RepeatedPtrField<v1::DialogTurn>& dialogue,
                           const AgentLimits& limits) {
  if (dialogue.size() > limits.max_turns) {
    return {grpc::StatusCode::RESOURCE_EXHAUSTED,
            absl::StrCat(rpc, ": dialogue: ", dialogue.size(), " turns, at most ", limits.max_turns)};
  }
  for (int i = 0; i < dialogue.size(); ++i) {
    if (grpc::Status st = CheckText(absl::StrCat(rpc, ": dialogue[", i, "].message"), dialogue[i].message(), limits, false);
        !st.ok()) {
      return st;
    }
  }
  return grpc::Status::OK;
}

grpc::Status CheckCount(absl::string_view rpc, int n, int most) {
  if (n < 0 || n > most) return Invalid(absl::StrCat(rpc, ": n = ", n, ", expected 0..", most));
  return grpc::Status::OK;
}

// A sampling temperature: finite, 0 (the default) to 10 (NaN passes every comparison, so it is named).
grpc::Status CheckTemperature(absl::string_view rpc, double t) {
  if (!std::isfinite(t) || t < 0 || t > 10) return Invalid(absl::StrCat(rpc, ": temperature = ", t, ", expected 0..10"));
  return grpc::Status::OK;
}

// The caller's own check (--credentials), but for a game token ("g1."): the coordinator minted it with
// the game-token key (--game-token-key-file of navchat-sim and navchat-coordinator), which this server
// lacks, so the simulator checks it on the call's first use.
absl::Status AuthorizeCaller(const rpc::Authenticator* callers, const grpc::ServerContext* context,
                             absl::string_view rpc_name) {
  absl::StatusOr<std::string> token = rpc::BearerToken(context, rpc_name, "this server checks its callers");
  if (token.ok() && absl::StartsWith(*token, "g1.")) return absl::OkStatus();
  return rpc::AuthorizeCall(callers, context, rpc_name, {rpc::Role::kNavigator}).status();
}

}  // namespace

NavigatorService::NavigatorService(std::shared_ptr<const sim::World> world, std::unique_ptr<NavigatorAgent> navigator,
                                   std::unique_ptr<SpeakerAgent> questioner, std::shared_ptr<grpc::Channel> simulator,
                                   Options options)
    : world_(std::move(world)), navigator_(std::move(navigator)), questioner_(std::move(questioner)),
      simulator_(std::move(simulator)), options_(std::move(options)),
      info_(AgentInfoFor("navigator", options_.policy, options_.questioner)) {}

grpc::Status NavigatorService::Describe(grpc::ServerContext*, const v1::DescribeRequest*, v1::AgentInfo* info) {
  *info = info_;
  return grpc::Status::OK;
}

grpc::Status NavigatorService::Ask(grpc::ServerContext* context, const v1::AskRequest* request,
                                   v1::AskResponse* response) {
  const AgentLimits& limits = options_.limits;
  if (request->session_id().empty()) return Invalid("Ask: session_id: empty");
  if (grpc::Status st = CheckText("Ask: target", request->target(), limits, true); !st.ok()) return st;
  if (grpc::Status st = CheckCount("Ask", request->n(), limits.max_utterances); !st.ok()) return st;
  if (grpc::Status st = CheckTemperature("Ask", request->temperature()); !st.ok()) return st;
  if (absl::Status st = AuthorizeCaller(options_.callers.get(), context, "Ask"); !st.ok()) return rpc::ToGrpc(st);
  absl::StatusOr<std::string> token = CallerToken(context, "Ask");
  if (!token.ok()) return rpc::ToGrpc(token.status());
  engine::GrpcSimulator sim(simulator_, *token, limits.sim_deadline);
  absl::StatusOr<std::vector<engine::Utterance>> questions = RunAsk(*questioner_, *world_, sim, engine::FromProto(*request));
  if (!questions.ok()) return Failed("Ask", questions.status());
  engine::ToProto(*questions, response->mutable_questions());
  return grpc::Status::OK;
}

// A rollout's arguments (`where`: "Rollout", "RolloutBatch: rollouts[3]"), as the engine's request.
static absl::StatusOr<engine::RolloutRequest> CheckedRollout(absl::string_view where, const v1::RolloutRequest& request,
                                                      const AgentLimits& limits) {
  auto invalid = [&](absl::string_view what) { return absl::InvalidArgumentError(absl::StrCat(where, ": ", what)); };
  if (request.session_id().empty()) return invalid("session_id: empty");
  if (request.max_actions() < 1 || request.max_actions() > limits.max_actions) {
    return invalid(absl::StrCat("max_actions = ", request.max_actions(), ", expected 1..", limits.max_actions));
  }
  if (request.keep_state_after() < 0 || request.keep_state_after() > request.max_actions()) {
    return invalid(absl::StrCat("keep_state_after = ", request.keep_state_after(), ", expected 0..max_actions"));
  }
  if (grpc::Status st = CheckText(absl::StrCat(where, ": target"), request.target(), limits, true); !st.ok()) {
    return rpc::FromGrpc(st);
  }
  if (grpc::Status st = CheckDialogue(where, request.dialogue(), limits); !st.ok()) return rpc::FromGrpc(st);
  if (!v1::HistoryCondition_IsValid(request.history())) {
    return invalid(absl::StrCat("history: ", static_cast<int>(request.history()), " is not a condition"));
  }
  absl::StatusOr<engine::RolloutRequest> req = engine::FromProto(request);
  if (!req.ok()) return rpc::Annotate(req.status(), where);
  return req;
}

grpc::Status NavigatorService::Rollout(grpc::ServerContext* context, const v1::RolloutRequest* request,
                                       v1::RolloutResponse* response) {
  const AgentLimits& limits = options_.limits;
  absl::StatusOr<engine::RolloutRequest> req = CheckedRollout("Rollout", *request, limits);
  if (!req.ok()) return rpc::ToGrpc(req.status());
  if (absl::Status st = AuthorizeCaller(options_.callers.get(), context, "Rollout"); !st.ok()) return rpc::ToGrpc(st);
  absl::StatusOr<std::string> token = CallerToken(context, "Rollout");
  if (!token.ok()) return rpc::ToGrpc(token.status());
  engine::GrpcSimulator sim(simulator_, *token, limits.sim_deadline);
  std::unique_ptr<engine::GrpcSimulator> oracle;
  if (!options_.oracle_token.empty()) {
    oracle = std::make_unique<engine::GrpcSimulator>(simulator_, options_.oracle_token, limits.sim_deadline);
  }
  absl::StatusOr<engine::RolloutResult> out =
      RunRollout(*navigator_, *world_, sim, oracle.get(), *req, [context] { return context->IsCancelled(); });
  if (!out.ok()) return Failed("Rollout", out.status());
  *response = engine::ToProto(*out);
  return grpc::Status::OK;
}

grpc::Status NavigatorService::RolloutBatch(grpc::ServerContext* context, const v1::RolloutBatchRequest* request,
                                            v1::RolloutBatchResponse* response) {
  const AgentLimits& limits = options_.limits;
  if (request->rollouts_size() < 1) return Invalid("RolloutBatch: rollouts: none");
  if (request->rollouts_size() > limits.max_rollouts) {
    return {grpc::StatusCode::RESOURCE_EXHAUSTED,
            absl::StrCat("RolloutBatch: rollouts: ", request->rollouts_size(), " items, at most ", limits.max_rollouts)};
  }
  std::vector<engine::RolloutRequest> reqs;
  for (int i = 0; i < request->rollouts_size(); ++i) {
    absl::StatusOr<engine::RolloutRequest> req =
        CheckedRollout(absl::StrCat("RolloutBatch: rollouts[", i, "]"), request->rollouts(i), limits);
    if (!req.ok()) return rpc::ToGrpc(req.status());
    reqs.push_back(*std::move(req));
  }
  if (absl::Status st = AuthorizeCaller(options_.callers.get(), context, "RolloutBatch"); !st.ok()) return rpc::ToGrpc(st);
  absl::StatusOr<std::string> token = CallerToken(context, "RolloutBatch");
  if (!token.ok()) return rpc::ToGrpc(token.status());
  engine::GrpcSimulator sim(simulator_, *token, limits.sim_deadline);  // no oracle: the teacher does not batch
  absl::StatusOr<std::vector<engine::RolloutResult>> out =
      RunRolloutBatch(*navigator_, *world_, sim, reqs, [context] { return context->IsCancelled(); });
  if (!out.ok()) return Failed("RolloutBatch", out.status());
  for (const engine::RolloutResult& r : *out) {
    v1::RolloutResponse* result = response->add_results();
    *result = engine::ToProto(r);
    // Only the last observation's signed state is read (the session's state after the rollout): the
    // others' would make a response of 64 rollouts of 80 actions tens of megabytes.
    for (int k = 0; k + 1 < result->observations_size(); ++k) result->mutable_observations(k)->clear_state();
  }
  return grpc::Status::OK;
}

GuideService::GuideService(std::shared_ptr<const sim::World> world, std::unique_ptr<SpeakerAgent> guide,
                           std::shared_ptr<grpc::Channel> simulator, Options options)
    : world_(std::move(world)), guide_(std::move(guide)), simulator_(std::move(simulator)),
      options_(std::move(options)), info_(AgentInfoFor("guide", options_.policy)) {}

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
  if (grpc::Status st = CheckCount("Answer", request->n(), limits.max_answers); !st.ok()) return st;
  if (grpc::Status st = CheckTemperature("Answer", request->temperature()); !st.ok()) return st;
  if (grpc::Status st = CheckDialogue("Answer", request->dialogue(), limits); !st.ok()) return st;
  absl::StatusOr<engine::AnswerRequest> req = engine::FromProto(*request);
  if (!req.ok()) return Failed("Answer", req.status());
  if (absl::Status st = AuthorizeCaller(options_.callers.get(), context, "Answer"); !st.ok()) return rpc::ToGrpc(st);
  absl::StatusOr<std::string> token = CallerToken(context, "Answer");
  if (!token.ok()) return rpc::ToGrpc(token.status());
  // The caller must be able to see the session itself (its owner, or an admin).
  engine::GrpcSimulator caller(simulator_, *token, limits.sim_deadline);
  // The simulator holds the read to the session's game, for this caller (PlannerViewRequest.asker).
  engine::GrpcSimulator own(simulator_, options_.token, limits.sim_deadline);
  own.set_asker(*token);
  absl::StatusOr<std::vector<engine::Utterance>> answers =
      RunAnswer(*guide_, *world_, caller, own, *req);
  if (!answers.ok()) return Failed("Answer", answers.status());
  engine::ToProto(*answers, response->mutable_answers());
  response->set_session_state(own.StateOf(request->session_id()));
  return grpc::Status::OK;
}

}  // namespace navchat::agents::service
