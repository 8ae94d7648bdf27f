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
  if (!record.ok()) {
    games_failed_.fetch_add(1, std::memory_order_relaxed);
    return rpc::ToGrpc(rpc::Annotate(record.status(), "PlayGame"));
  }
  for (const v1::BranchChoice& c : record->branch_choices()) branches_.fetch_add(c.branches_size(), std::memory_order_relaxed);
  branch_choices_.fetch_add(record->branch_choices_size(), std::memory_order_relaxed);
  {
    absl::MutexLock lock(&mu_);
    ++games_by_end_[record->end_reason()];
  }
  *response = *std::move(record);
  return grpc::Status::OK;
}

void CoordinatorService::AddMetrics(rpc::RpcMetrics* metrics) {
  if (metrics == nullptr) return;
  metrics->AddText([this] {
    std::string out =
        "# HELP navchat_games_total Games played to the end, by end reason.\n# TYPE navchat_games_total counter\n";
    absl::MutexLock lock(&mu_);
    for (const auto& [reason, n] : games_by_end_) absl::StrAppend(&out, "navchat_games_total{end_reason=\"", reason, "\"} ", n, "\n");
    return out;
  });
  const std::pair<const char*, const std::atomic<int64_t>*> counters[] = {
      {"navchat_games_failed_total", &games_failed_},
      {"navchat_branch_choices_total", &branch_choices_},
      {"navchat_branches_total", &branches_}};
  const char* help[] = {"Games that failed (a port call's error).", "Questions at which branches were rolled out.",
                        "Branch rollouts (N x N x rollouts a choice)."};
  for (int k = 0; k < 3; ++k) {
    const std::atomic<int64_t>* c = counters[k].second;
    metrics->AddExtra({counters[k].first, help[k], "counter", [c] { return static_cast<double>(c->load()); }});
  }
  const engine::Usage* u = &engine_.usage();
  const std::pair<const char*, const std::atomic<int64_t>*> calls[] = {
      {"simulator", &u->simulator_calls}, {"navigator", &u->navigator_calls}, {"guide", &u->guide_calls}};
  for (const auto& [port, counter] : calls) {
    metrics->AddExtra({absl::StrCat("navchat_engine_", port, "_calls_total"),
                       absl::StrCat("Calls the game engine made to the ", port, "."), "counter",
                       [c = counter] { return static_cast<double>(c->load()); }});
  }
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
