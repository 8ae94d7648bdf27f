#include "sim_client/sim_client.h"

#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "rpc/status.h"

namespace navchat::sim_client {

SimClient::SimClient(std::shared_ptr<grpc::Channel> channel, std::string token, absl::Duration deadline,
                     bool keep_states)
    : stub_(v1::Simulator::NewStub(std::move(channel))), token_(std::move(token)), deadline_(deadline),
      keep_states_(keep_states) {}

SimClient SimClient::Connect(const std::string& address, std::string token, bool keep_states) {
  absl::StatusOr<std::shared_ptr<grpc::Channel>> channel = rpc::MakeChannel(address);
  // An address MakeChannel refuses (empty) still gives a client, whose calls fail.
  return SimClient(channel.ok() ? *channel : grpc::CreateChannel(address, grpc::InsecureChannelCredentials()),
                   std::move(token), absl::Seconds(30), keep_states);
}

absl::StatusOr<v1::Observation> PlayStream::Step(const std::string& session_id, v1::Action action) {
  if (finished_) return absl::FailedPreconditionError("Play: the stream is finished");
  v1::PlayRequest request;
  request.set_session_id(session_id);
  request.set_action(action);
  v1::PlayResponse response;
  if (!stream_->Write(request) || !stream_->Read(&response)) {
    finished_ = true;
    return rpc::FromGrpc(stream_->Finish());
  }
  if (response.code() != 0) {
    return rpc::FromCode(response.code(), response.error());
  }
  return std::move(*response.mutable_observation());
}

absl::Status PlayStream::Finish() {
  if (finished_) return absl::OkStatus();
  finished_ = true;
  stream_->WritesDone();
  return rpc::FromGrpc(stream_->Finish());
}

std::unique_ptr<PlayStream> SimClient::Play() {
  auto play = std::make_unique<PlayStream>();
  play->context_.AddMetadata("authorization", "Bearer " + token_);
  if (keep_states_) play->context_.AddMetadata("navchat-client-held", "1");
  play->stream_ = stub_->Play(&play->context_);
  return play;
}

void SimClient::Prepare(grpc::ClientContext* context) const {
  rpc::PrepareCall(context, token_, deadline_);
  if (keep_states_) context->AddMetadata("navchat-client-held", "1");  // this client keeps its sessions' states
}

std::string SimClient::StateOf(const std::string& session_id) const {
  if (!keep_states_) return "";
  absl::MutexLock lock(&states_->mu);
  auto it = states_->by_session.find(session_id);
  return it == states_->by_session.end() ? "" : it->second;
}

void SimClient::Remember(const std::string& session_id, const std::string& state) {
  if (session_id.empty() || state.empty()) return;
  absl::MutexLock lock(&states_->mu);
  states_->by_session[session_id] = state;
}

void SimClient::Keep(const v1::Observation& o) { Remember(o.session_id(), o.state()); }

namespace {
template <typename Response, typename Call>
absl::StatusOr<Response> Invoke(Call call) {
  Response response;
  grpc::Status status = call(&response);
  if (!status.ok()) return rpc::FromGrpc(status);
  return response;
}
}  // namespace

// A replica started with another token key refuses the state it was sent (a misconfigured replica among
// the balanced ones): the call is tried once more, which round_robin sends to the next replica.
bool ForeignKey(const absl::Status& st) {
  return st.code() == absl::StatusCode::kInvalidArgument && absl::StrContains(st.message(), "with another key");
}

#define NAVCHAT_RPC(Method, request, Response)                                   \
  absl::StatusOr<Response> r;                                                    \
  for (int attempt = 0; attempt < 2; ++attempt) {                                \
    grpc::ClientContext context;                                                 \
    Prepare(&context);                                                           \
    r = Invoke<Response>([&](Response* out) {                                    \
      return stub_->Method(&context, request, out);                              \
    });                                                                          \
    if (r.ok() || !ForeignKey(r.status())) break;                                \
  }                                                                              \
  static_assert(true, "")

absl::StatusOr<v1::ListScenesResponse> SimClient::ListScenes() {
  v1::ListScenesRequest req;
  NAVCHAT_RPC(ListScenes, req, v1::ListScenesResponse);
  return r;
}

absl::StatusOr<v1::ListEpisodesResponse> SimClient::ListEpisodes(const std::string& split, int page_size,
                                                                 const std::string& page_token) {
  v1::ListEpisodesRequest req;
  req.set_split(split);
  req.set_page_size(page_size);
  req.set_page_token(page_token);
  NAVCHAT_RPC(ListEpisodes, req, v1::ListEpisodesResponse);
  return r;
}

absl::StatusOr<v1::Observation> SimClient::Start(const std::string& episode_id, const std::string& guide,
                                                 const std::string& run) {
  v1::StartSessionRequest req;
  req.set_episode_id(episode_id);
  req.set_guide(guide);
  req.set_run_id(run);
  NAVCHAT_RPC(StartSession, req, v1::StartSessionResponse);
  if (!r.ok()) return r.status();
  Keep(r->observation());
  return r->observation();
}

absl::StatusOr<v1::Observation> SimClient::Observe(const std::string& session_id) {
  v1::ObserveRequest req;
  req.set_session_id(session_id);
  req.set_state(StateOf(session_id));
  NAVCHAT_RPC(Observe, req, v1::ObserveResponse);
  if (!r.ok()) return r.status();
  Keep(r->observation());
  return r->observation();
}

absl::StatusOr<v1::Observation> SimClient::Act(const std::string& session_id, v1::Action action) {
  v1::ActRequest req;
  req.set_session_id(session_id);
  req.set_action(action);
  req.set_state(StateOf(session_id));
  NAVCHAT_RPC(Act, req, v1::ActResponse);
  if (!r.ok()) return r.status();
  Keep(r->observation());
  return r->observation();
}

absl::StatusOr<v1::ActBatchResponse> SimClient::ActBatch(const v1::ActBatchRequest& request) {
  v1::ActBatchRequest req = request;
  for (v1::ActRequest& act : *req.mutable_acts()) {
    if (act.state().empty()) act.set_state(StateOf(act.session_id()));
  }
  NAVCHAT_RPC(ActBatch, req, v1::ActBatchResponse);
  if (r.ok()) {
    for (const v1::ActResult& result : r->results()) {
      if (result.code() == 0) Keep(result.observation());
    }
  }
  return r;
}

absl::StatusOr<std::vector<v1::Observation>> SimClient::Fork(const std::string& session_id, int count) {
  v1::ForkRequest req;
  req.set_session_id(session_id);
  req.set_count(count);
  req.set_state(StateOf(session_id));
  NAVCHAT_RPC(Fork, req, v1::ForkResponse);
  if (!r.ok()) return r.status();
  for (const v1::Observation& o : r->observations()) Keep(o);
  return std::vector<v1::Observation>(r->observations().begin(), r->observations().end());
}

absl::StatusOr<int> SimClient::Close(const std::vector<std::string>& session_ids) {
  v1::CloseRequest req;
  for (const std::string& id : session_ids) req.add_session_ids(id);
  NAVCHAT_RPC(Close, req, v1::CloseResponse);
  if (!r.ok()) return r.status();
  absl::MutexLock lock(&states_->mu);
  for (const std::string& id : session_ids) states_->by_session.erase(id);
  return r->closed();
}

absl::StatusOr<v1::PlannerViewResponse> SimClient::PlannerView(const std::string& session_id, int hops) {
  v1::PlannerViewRequest req;
  req.set_session_id(session_id);
  req.set_hops(hops);
  req.set_state(StateOf(session_id));
  NAVCHAT_RPC(PlannerView, req, v1::PlannerViewResponse);
  return r;
}

absl::StatusOr<v1::Score> SimClient::Score(const std::string& session_id) {
  v1::ScoreRequest req;
  req.set_session_id(session_id);
  req.set_state(StateOf(session_id));
  NAVCHAT_RPC(Score, req, v1::ScoreResponse);
  if (!r.ok()) return r.status();
  return r->score();
}

absl::StatusOr<v1::Run> SimClient::CreateRun(const std::string& split, int max_actions) {
  v1::CreateRunRequest req;
  req.set_split(split);
  req.set_max_actions(max_actions);
  NAVCHAT_RPC(CreateRun, req, v1::Run);
  return r;
}


absl::StatusOr<v1::ExportSessionResponse> SimClient::Export(const std::string& session_id, bool close) {
  v1::ExportSessionRequest req;
  req.set_session_id(session_id);
  req.set_close(close);
  req.set_state(StateOf(session_id));
  NAVCHAT_RPC(ExportSession, req, v1::ExportSessionResponse);
  if (r.ok() && close) {  // a move: the session lives on only in the token
    absl::MutexLock lock(&states_->mu);
    states_->by_session.erase(session_id);
  }
  return r;
}

absl::StatusOr<v1::Observation> SimClient::Resume(const std::string& token) {
  v1::ResumeSessionRequest req;
  req.set_token(token);
  NAVCHAT_RPC(ResumeSession, req, v1::ResumeSessionResponse);
  if (!r.ok()) return r.status();
  Keep(r->observation());
  return r->observation();
}

absl::StatusOr<int> SimClient::LoadEpisodes(const std::string& split, const std::string& json, bool hidden) {
  v1::LoadEpisodesRequest req;
  req.set_split(split);
  req.set_json(json);
  req.set_hidden(hidden);
  NAVCHAT_RPC(LoadEpisodes, req, v1::LoadEpisodesResponse);
  if (!r.ok()) return r.status();
  return r->episodes();
}

#undef NAVCHAT_RPC

}  // namespace navchat::sim_client
