#include "server/coordinator_service.h"

#include <algorithm>
#include <cmath>
#include <random>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "engine/options.h"
#include "rpc/channel.h"
#include "rpc/serve.h"
#include "rpc/status.h"

namespace navchat::server {
namespace {

absl::StatusOr<std::string> CallerToken(const grpc::ServerContext* context) {
  return rpc::BearerToken(context, "Coordinator", "the coordinator asks the simulator with it");
}

// A game's agent port whose Describe is the coordinator's (asked once for all games).
class GameNavigator final : public engine::NavigatorPort {
 public:
  GameNavigator(engine::NavigatorPort* calls, const engine::GameEngine* describe) : calls_(calls), describe_(describe) {}
  absl::StatusOr<v1::AgentInfo> Describe() override {
    absl::StatusOr<v1::CoordinatorInfo> info = describe_->Describe();
    if (!info.ok()) return info.status();
    return info->navigator();
  }
  absl::StatusOr<std::vector<engine::Utterance>> Ask(const engine::AskRequest& r) override { return calls_->Ask(r); }
  absl::StatusOr<engine::RolloutResult> Rollout(const engine::RolloutRequest& r) override { return calls_->Rollout(r); }
  absl::StatusOr<std::vector<engine::RolloutResult>> RolloutBatch(const std::vector<engine::RolloutRequest>& r) override {
    return calls_->RolloutBatch(r);
  }

 private:
  engine::NavigatorPort* calls_;
  const engine::GameEngine* describe_;
};
class GameGuide final : public engine::GuidePort {
 public:
  GameGuide(engine::GuidePort* calls, const engine::GameEngine* describe) : calls_(calls), describe_(describe) {}
  absl::StatusOr<v1::AgentInfo> Describe() override {
    absl::StatusOr<v1::CoordinatorInfo> info = describe_->Describe();
    if (!info.ok()) return info.status();
    return info->guide();
  }
  absl::StatusOr<std::vector<engine::Utterance>> Answer(const engine::AnswerRequest& r) override { return calls_->Answer(r); }

 private:
  engine::GuidePort* calls_;
  const engine::GameEngine* describe_;
};

std::string NewGameId() {
  static thread_local std::random_device device;
  return absl::StrFormat("%08x%08x%08x%08x", device(), device(), device(), device());
}

void AddUsage(engine::Usage& to, const engine::Usage& from) {
  to.simulator_calls += from.simulator_calls.load();
  to.navigator_calls += from.navigator_calls.load();
  to.guide_calls += from.guide_calls.load();
  to.simulator_us += from.simulator_us.load();
  to.navigator_us += from.navigator_us.load();
  to.guide_us += from.guide_us.load();
  to.ask_calls += from.ask_calls.load();
  to.ask_us += from.ask_us.load();
}

// The token the coordinator's Describe calls present to the agents (Describe is public): none once games
// run on game tokens, so that no agent ever sees the coordinator's own navigator credential.
std::string DescribeToken(const CoordinatorOptions& o) { return o.game_signer != nullptr ? "" : o.navigator_token; }

}  // namespace

CoordinatorService::CoordinatorService(CoordinatorOptions options)
    : options_(std::move(options)), sim_(v1::Simulator::NewStub(options_.simulator)),
      simulator_(options_.simulator, options_.navigator_token, options_.call_deadline),
      navigator_(options_.navigator, DescribeToken(options_), options_.call_deadline),
      guide_(options_.guide, DescribeToken(options_), options_.call_deadline), executor_(options_.max_concurrency),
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
  if (const double t = request->options().temperature(); !std::isfinite(t)) {
    return {grpc::StatusCode::INVALID_ARGUMENT, absl::StrCat("PlayGame: options.temperature: ", t, ", expected 0..10")};
  }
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
  // The game's own ports: its session started with its rules (and game token), its agents called with
  // its tokens, the guide's counted reads carried on in the game's session states.
  v1::GameRules rules;
  if (absl::StatusOr<v1::GameOptions> o = engine::NormalizeGameOptions(request->options()); o.ok()) {
    rules.set_ask_every(o->ask_every());
    rules.set_max_exchanges(o->max_exchanges());
    // N answers at a question under RMM, and room for a guide's read retried after it restarted mid-answer.
    rules.set_answers_per_question(std::min(o->branches() + 2, 4));
  }  // else the engine refuses the options by name
  std::string coordinator_token, navigator_token = options_.navigator_token;
  if (options_.game_signer != nullptr) {
    const absl::Time now = absl::Now();
    const std::string game = NewGameId();
    coordinator_token = options_.game_signer->Sign({game, true, now + options_.game_token_ttl}, now);
    navigator_token = options_.game_signer->Sign({game, false, now + options_.game_token_ttl}, now);
  }
  engine::GrpcSimulator game_sim(options_.simulator, options_.navigator_token, options_.call_deadline);
  game_sim.set_game(rules, coordinator_token);
  engine::GrpcNavigator game_nav(options_.navigator, navigator_token, options_.call_deadline);
  engine::GrpcGuide game_guide(options_.guide, coordinator_token.empty() ? options_.navigator_token : coordinator_token,
                               options_.call_deadline);
  game_guide.set_state_sink(&game_sim);
  GameNavigator nav(&game_nav, &engine_);
  GameGuide guide(&game_guide, &engine_);
  engine::GameEngine game_engine({&game_sim, &nav, &guide, options_.guide_name}, &executor_);
  absl::StatusOr<v1::GameRecord> record = game_engine.Play(*episode, request->options(), &scorer);
  AddUsage(usage_, game_engine.usage());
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
  const engine::Usage* u = &usage_;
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
