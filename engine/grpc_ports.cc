#include "engine/grpc_ports.h"

#include "engine/convert.h"
#include "rpc/channel.h"
#include "rpc/status.h"

namespace navchat::engine {

GrpcSimulator::GrpcSimulator(std::shared_ptr<grpc::Channel> channel, std::string token, absl::Duration deadline)
    : client_(std::move(channel), std::move(token), deadline) {}

absl::StatusOr<v1::Observation> GrpcSimulator::Start(const std::string& episode_id, const std::string& guide,
                                                     const std::string& run) {
  return client_.Start(episode_id, guide, run);
}
absl::StatusOr<v1::Observation> GrpcSimulator::Observe(const std::string& session) { return client_.Observe(session); }
absl::StatusOr<v1::Observation> GrpcSimulator::Act(const std::string& session, v1::Action action) {
  return client_.Act(session, action);
}
absl::StatusOr<std::vector<v1::Observation>> GrpcSimulator::Fork(const std::string& session, int count) {
  return client_.Fork(session, count);
}
absl::Status GrpcSimulator::Close(const std::vector<std::string>& sessions) { return client_.Close(sessions).status(); }
absl::StatusOr<v1::PlannerViewResponse> GrpcSimulator::PlannerView(const std::string& session) {
  return client_.PlannerView(session);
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
  return FromProto(out->answers());
}

}  // namespace navchat::engine
