#include "clients/coordinator_service.h"

#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "server/grpc_status.h"
#include "server/serve.h"

namespace navchat::clients {
namespace {

absl::StatusOr<std::string> CallerToken(const grpc::ServerContext* context) {
  return server::BearerToken(context, "Coordinator", "the coordinator asks the simulator with it");
}

}  // namespace

CoordinatorService::CoordinatorService(GameEndpoints endpoints, RetryPolicy retry)
    : endpoints_(endpoints), runner_(std::move(endpoints), retry), sim_(v1::Simulator::NewStub(endpoints_.simulator)) {}

grpc::Status CoordinatorService::Describe(grpc::ServerContext*, const v1::DescribeRequest*, v1::CoordinatorInfo* info) {
  absl::StatusOr<v1::CoordinatorInfo> d = runner_.Describe();
  if (!d.ok()) return server::ToGrpc(d.status());
  *info = *d;
  return grpc::Status::OK;
}

absl::StatusOr<v1::Episode> CoordinatorService::FindEpisode(const std::string& id) {
  {
    absl::MutexLock lock(&mu_);
    auto it = episodes_.find(id);
    if (it != episodes_.end()) return it->second;
  }
  absl::StatusOr<std::vector<v1::Episode>> all = ListAllEpisodes(sim_.get(), endpoints_.navigator_token, "");
  if (!all.ok()) return all.status();
  absl::MutexLock lock(&mu_);
  for (v1::Episode& ep : *all) episodes_[ep.episode_id()] = std::move(ep);
  auto it = episodes_.find(id);
  if (it == episodes_.end()) return absl::NotFoundError(absl::StrCat("PlayGame: episode_id: '", id, "' is not an episode of the simulator"));
  return it->second;
}

grpc::Status CoordinatorService::PlayGame(grpc::ServerContext* context, const v1::PlayGameRequest* request,
                                          v1::GameRecord* response) {
  absl::StatusOr<std::string> token = CallerToken(context);
  if (!token.ok()) return server::ToGrpc(token.status());
  if (request->episode_id().empty()) return {grpc::StatusCode::INVALID_ARGUMENT, "PlayGame: episode_id: empty"};
  // The caller must be known to the simulator.
  v1::ListScenesResponse scenes;
  {
    grpc::ClientContext check;
    check.AddMetadata("authorization", "Bearer " + *token);
    check.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(30));
    grpc::Status st = sim_->ListScenes(&check, v1::ListScenesRequest(), &scenes);
    if (!st.ok()) return {st.error_code(), absl::StrCat("PlayGame: the caller's credential: ", st.error_message())};
  }
  absl::StatusOr<v1::Episode> episode = FindEpisode(request->episode_id());
  if (!episode.ok()) return server::ToGrpc(episode.status());
  absl::StatusOr<v1::GameRecord> record = runner_.Play(*episode, request->options(), *token);
  if (!record.ok()) return server::ToGrpc(absl::Status(record.status().code(), absl::StrCat("PlayGame: ", record.status().message())));
  *response = *std::move(record);
  return grpc::Status::OK;
}

grpc::Status CoordinatorService::ListEpisodes(grpc::ServerContext* context, const v1::ListEpisodesRequest* request,
                                              v1::ListEpisodesResponse* response) {
  absl::StatusOr<std::string> token = CallerToken(context);
  if (!token.ok()) return server::ToGrpc(token.status());
  grpc::ClientContext forward;
  forward.AddMetadata("authorization", "Bearer " + *token);
  forward.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(30));
  return sim_->ListEpisodes(&forward, *request, response);
}

}  // namespace navchat::clients
