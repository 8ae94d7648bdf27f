#include "server/coordinator_service.h"

#include "absl/strings/str_cat.h"
#include "rpc/channel.h"
#include "rpc/serve.h"
#include "rpc/status.h"

namespace navchat::server {
namespace {

absl::StatusOr<std::string> CallerToken(const grpc::ServerContext* context) {
  return rpc::BearerToken(context, "Coordinator", "the coordinator asks the simulator with it");
}

}  // namespace

CoordinatorService::CoordinatorService(CoordinatorOptions options)
    : options_(std::move(options)), sim_(v1::Simulator::NewStub(options_.simulator)),
      simulator_(options_.simulator, options_.navigator_token, options_.call_deadline),
      navigator_(options_.navigator, options_.navigator_token, options_.call_deadline),
      guide_(options_.guide, options_.navigator_token, options_.call_deadline), executor_(options_.max_concurrency),
      engine_({&simulator_, &navigator_, &guide_, options_.guide_name}, &executor_) {}

grpc::Status CoordinatorService::Describe(grpc::ServerContext*, const v1::DescribeRequest*, v1::CoordinatorInfo* info) {
  absl::StatusOr<v1::CoordinatorInfo> d = engine_.Describe();
  if (!d.ok()) return rpc::ToGrpc(d.status());
  *info = *d;
  return grpc::Status::OK;
}

absl::StatusOr<v1::Episode> CoordinatorService::FindEpisode(const std::string& id) {
  {
    absl::MutexLock lock(&mu_);
    auto it = episodes_.find(id);
    if (it != episodes_.end()) return it->second;
  }
  absl::StatusOr<std::vector<v1::Episode>> all = engine::ListAllEpisodes(sim_.get(), options_.navigator_token, "");
  if (!all.ok()) return all.status();
  absl::MutexLock lock(&mu_);
  for (v1::Episode& ep : *all) episodes_[ep.episode_id()] = std::move(ep);
  auto it = episodes_.find(id);
  if (it == episodes_.end()) {
    return absl::NotFoundError(absl::StrCat("PlayGame: episode_id: '", id, "' is not an episode of the simulator"));
  }
  return it->second;
}

grpc::Status CoordinatorService::PlayGame(grpc::ServerContext* context, const v1::PlayGameRequest* request,
                                          v1::GameRecord* response) {
  if (auto who = rpc::AuthorizeCall(options_.callers.get(), context, "PlayGame", {rpc::Role::kNavigator, rpc::Role::kEvaluator}); !who.ok()) {
    return rpc::ToGrpc(who.status());
  }
  absl::StatusOr<std::string> token = CallerToken(context);
  if (!token.ok()) return rpc::ToGrpc(token.status());
  if (request->episode_id().empty()) return {grpc::StatusCode::INVALID_ARGUMENT, "PlayGame: episode_id: empty"};
  // The caller must be known to the simulator (so an unknown token cannot spend the coordinator's).
  engine::GrpcSimulator scorer(options_.simulator, *token, options_.call_deadline);
  {
    grpc::ClientContext check;
    rpc::PrepareCall(&check, *token, absl::Seconds(30));
    v1::ListScenesResponse scenes;
    grpc::Status st = sim_->ListScenes(&check, v1::ListScenesRequest(), &scenes);
    if (!st.ok()) return {st.error_code(), absl::StrCat("PlayGame: the caller's credential: ", st.error_message())};
  }
  absl::StatusOr<v1::Episode> episode = FindEpisode(request->episode_id());
  if (!episode.ok()) return rpc::ToGrpc(episode.status());
  absl::StatusOr<v1::GameRecord> record = engine_.Play(*episode, request->options(), &scorer);
  if (!record.ok()) return rpc::ToGrpc(rpc::Annotate(record.status(), "PlayGame"));
  *response = *std::move(record);
  return grpc::Status::OK;
}

grpc::Status CoordinatorService::ListEpisodes(grpc::ServerContext* context, const v1::ListEpisodesRequest* request,
                                              v1::ListEpisodesResponse* response) {
  if (auto who = rpc::AuthorizeCall(options_.callers.get(), context, "ListEpisodes", {rpc::Role::kNavigator, rpc::Role::kGuide, rpc::Role::kEvaluator}); !who.ok()) {
    return rpc::ToGrpc(who.status());
  }
  absl::StatusOr<std::string> token = CallerToken(context);
  if (!token.ok()) return rpc::ToGrpc(token.status());
  grpc::ClientContext forward;
  rpc::PrepareCall(&forward, *token, absl::Seconds(30));
  return sim_->ListEpisodes(&forward, *request, response);
}

grpc::Status CoordinatorService::CreateRun(grpc::ServerContext* context, const v1::CreateRunRequest* request,
                                           v1::Run* response) {
  if (auto who = rpc::AuthorizeCall(options_.callers.get(), context, "CreateRun", {rpc::Role::kEvaluator}); !who.ok()) {
    return rpc::ToGrpc(who.status());
  }
  absl::StatusOr<std::string> token = CallerToken(context);
  if (!token.ok()) return rpc::ToGrpc(token.status());
  grpc::ClientContext forward;
  rpc::PrepareCall(&forward, *token, absl::Seconds(30));
  return sim_->CreateRun(&forward, *request, response);
}

}  // namespace navchat::server
