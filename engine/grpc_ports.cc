#include "engine/grpc_ports.h"

#include "engine/convert.h"
#include "rpc/channel.h"
#include "rpc/status.h"

namespace navchat::engine {

GrpcSimulator::GrpcSimulator(std::shared_ptr<grpc::Channel> channel, std::string token, absl::Duration deadline)
    : client_(channel, token, deadline), stub_(v1::Simulator::NewStub(channel)), token_(std::move(token)),
      deadline_(deadline) {}

absl::StatusOr<v1::Observation> GrpcSimulator::Start(const std::string& episode_id, const std::string& guide,
                                                     const std::string& run) {
  if (!game_) return client_.Start(episode_id, guide, run);
  v1::StartSessionRequest req;
  req.set_episode_id(episode_id);
  req.set_guide(guide);
  req.set_run_id(run);
  *req.mutable_rules() = rules_;
  req.set_game_token(game_token_);
  grpc::ClientContext context;
  rpc::PrepareCall(&context, token_, deadline_);
  context.AddMetadata("navchat-client-held", "1");
  v1::StartSessionResponse out;
  const grpc::Status st = stub_->StartSession(&context, req, &out);
  if (!st.ok()) return rpc::FromGrpc(st);
  client_.Remember(out.observation().session_id(), out.observation().state());
  return out.observation();
}
absl::StatusOr<v1::Observation> GrpcSimulator::Observe(const std::string& session) { return client_.Observe(session); }
absl::StatusOr<v1::Observation> GrpcSimulator::Act(const std::string& session, v1::Action action) {
  return client_.Act(session, action);
}
absl::StatusOr<std::vector<absl::StatusOr<v1::Observation>>> GrpcSimulator::ActBatch(
    const std::vector<SessionAction>& acts) {
  v1::ActBatchRequest req;
  for (const SessionAction& a : acts) {
    v1::ActRequest* act = req.add_acts();
    act->set_session_id(a.session);
    act->set_action(a.action);
  }
  absl::StatusOr<v1::ActBatchResponse> out = client_.ActBatch(req);  // sends and keeps each session's state
  if (!out.ok()) return out.status();
  if (out->results_size() != static_cast<int>(acts.size())) {
    return absl::InternalError(absl::StrCat("simulator ActBatch: ", out->results_size(), " results for ", acts.size(), " acts"));
  }
  std::vector<absl::StatusOr<v1::Observation>> results;
  results.reserve(acts.size());
  for (const v1::ActResult& r : out->results()) {
    if (r.code() == 0) {
      results.push_back(r.observation());
    } else {
      results.push_back(rpc::FromCode(r.code(), r.error()));
    }
  }
  return results;
}
absl::StatusOr<std::vector<v1::Observation>> GrpcSimulator::Fork(const std::string& session, int count) {
  return client_.Fork(session, count);
}
absl::Status GrpcSimulator::Close(const std::vector<std::string>& sessions) { return client_.Close(sessions).status(); }
absl::StatusOr<v1::PlannerViewResponse> GrpcSimulator::PlannerView(const std::string& session) {
  if (asker_.empty()) return client_.PlannerView(session);
  v1::PlannerViewRequest req;
  req.set_session_id(session);
  req.set_state(client_.StateOf(session));
  req.set_asker(asker_);
  grpc::ClientContext context;
  rpc::PrepareCall(&context, token_, deadline_);
  context.AddMetadata("navchat-client-held", "1");
  v1::PlannerViewResponse out;
  const grpc::Status st = stub_->PlannerView(&context, req, &out);
  if (!st.ok()) return rpc::FromGrpc(st);
  client_.Remember(session, out.state());
  return out;
}
absl::StatusOr<v1::Score> GrpcSimulator::Score(const std::string& session) { return client_.Score(session); }

namespace {

template <typename Response, typename Invoke>
absl::StatusOr<Response> Call(const std::string& token, absl::Duration deadline, Invoke invoke) {
  grpc::ClientContext context;
  rpc::PrepareCall(&context, token, deadline);
  Response response;
  const grpc::Status status = invoke(&context, &response);
  if (!status.ok()) return rpc::FromGrpc(status);
  return response;
}

}  // namespace

GrpcNavigator::GrpcNavigator(std::shared_ptr<grpc::Channel> channel, std::string token, absl::Duration deadline)
    : stub_(v1::Navigator::NewStub(std::move(channel))), token_(std::move(token)), deadline_(deadline) {}

absl::StatusOr<v1::AgentInfo> GrpcNavigator::Describe() {
  return Call<v1::AgentInfo>(token_, deadline_,
                             [&](auto* c, auto* out) { return stub_->Describe(c, v1::DescribeRequest(), out); });
}

absl::StatusOr<std::vector<Utterance>> GrpcNavigator::Ask(const AskRequest& request) {
  const v1::AskRequest req = ToProto(request);
  auto out = Call<v1::AskResponse>(token_, deadline_, [&](auto* c, auto* o) { return stub_->Ask(c, req, o); });
  if (!out.ok()) return out.status();
  return FromProto(out->questions());
}

absl::StatusOr<RolloutResult> GrpcNavigator::Rollout(const RolloutRequest& request) {
  const v1::RolloutRequest req = ToProto(request);
  auto out = Call<v1::RolloutResponse>(token_, deadline_, [&](auto* c, auto* o) { return stub_->Rollout(c, req, o); });
  if (!out.ok()) return out.status();
  return FromProto(*out);
}

absl::StatusOr<std::vector<RolloutResult>> GrpcNavigator::RolloutBatch(const std::vector<RolloutRequest>& requests) {
  v1::RolloutBatchRequest req;
  for (const RolloutRequest& r : requests) *req.add_rollouts() = ToProto(r);
  auto out = Call<v1::RolloutBatchResponse>(token_, deadline_, [&](auto* c, auto* o) { return stub_->RolloutBatch(c, req, o); });
  if (!out.ok()) return out.status();
  if (out->results_size() != static_cast<int>(requests.size())) {
    return absl::InternalError(absl::StrCat("RolloutBatch: ", out->results_size(), " results for ", requests.size(), " rollouts"));
  }
  std::vector<RolloutResult> results;
  results.reserve(requests.size());
  for (const v1::RolloutResponse& r : out->results()) results.push_back(FromProto(r));
  return results;
}

GrpcGuide::GrpcGuide(std::shared_ptr<grpc::Channel> channel, std::string token, absl::Duration deadline)
    : stub_(v1::Guide::NewStub(std::move(channel))), token_(std::move(token)), deadline_(deadline) {}

absl::StatusOr<v1::AgentInfo> GrpcGuide::Describe() {
  return Call<v1::AgentInfo>(token_, deadline_,
                             [&](auto* c, auto* out) { return stub_->Describe(c, v1::DescribeRequest(), out); });
}

absl::StatusOr<std::vector<Utterance>> GrpcGuide::Answer(const AnswerRequest& request) {
  const v1::AnswerRequest req = ToProto(request);
  auto out = Call<v1::AnswerResponse>(token_, deadline_, [&](auto* c, auto* o) { return stub_->Answer(c, req, o); });
  if (!out.ok()) return out.status();
  if (states_ != nullptr && !out->session_state().empty()) states_->Remember(request.session, out->session_state());
  return FromProto(out->answers());
}

}  // namespace navchat::engine
