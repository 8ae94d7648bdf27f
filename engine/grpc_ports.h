// The ports over gRPC: a simulator (navchat-sim), a navigator and a guide (agent servers), each with
// the caller's credential on every call and a per-call deadline. Retries and waiting for a server
// that restarts are the channel's (rpc::MakeChannel's service config). Thread-safe.
#ifndef NAVCHAT_ENGINE_GRPC_PORTS_H_
#define NAVCHAT_ENGINE_GRPC_PORTS_H_

#include <memory>
#include <string>

#include "absl/time/time.h"
#include "engine/ports.h"
#include "grpcpp/grpcpp.h"
#include "navchat/v1/agents.grpc.pb.h"
#include "rpc/channel.h"
#include "rpc/status.h"
#include "sim_client/sim_client.h"

namespace navchat::engine {

class GrpcSimulator final : public SimulatorPort {
 public:
  GrpcSimulator(std::shared_ptr<grpc::Channel> channel, std::string token, absl::Duration deadline = absl::Seconds(60));
  absl::StatusOr<v1::Observation> Start(const std::string& episode_id, const std::string& guide,
                                        const std::string& run) override;
  absl::StatusOr<v1::Observation> Observe(const std::string& session) override;
  absl::StatusOr<v1::Observation> Act(const std::string& session, v1::Action action) override;
  absl::StatusOr<std::vector<absl::StatusOr<v1::Observation>>> ActBatch(const std::vector<SessionAction>& acts) override;
  absl::StatusOr<std::vector<v1::Observation>> Fork(const std::string& session, int count) override;
  absl::Status Close(const std::vector<std::string>& sessions) override;
  absl::StatusOr<v1::PlannerViewResponse> PlannerView(const std::string& session) override;
  absl::StatusOr<v1::Score> Score(const std::string& session) override;
  std::string StateOf(const std::string& session) override { return client_.StateOf(session); }
  void Remember(const std::string& session, const std::string& state) override { client_.Remember(session, state); }

  // A guide's port: its PlannerView calls name `asker_token` (the bearer token of the navigator it
  // answers, PlannerViewRequest.asker), and the state they return (the question counted) is kept.
  // Set before the port is shared.
  void set_asker(std::string asker_token) { asker_ = std::move(asker_token); }
  // A game's port: its Start calls carry the game's rules and the coordinator's game token
  // (StartSessionRequest.rules, .game_token). Set before the port is shared.
  void set_game(v1::GameRules rules, std::string game_token) {
    rules_ = std::move(rules);
    game_token_ = std::move(game_token);
    game_ = true;
  }

 private:
  sim_client::SimClient client_;
  std::unique_ptr<v1::Simulator::Stub> stub_;
  std::string token_;
  absl::Duration deadline_;
  std::string asker_;
  v1::GameRules rules_;
  std::string game_token_;
  bool game_ = false;
};

class GrpcNavigator final : public NavigatorPort {
 public:
  GrpcNavigator(std::shared_ptr<grpc::Channel> channel, std::string token, absl::Duration deadline = absl::Seconds(60));
  absl::StatusOr<v1::AgentInfo> Describe() override;
  absl::StatusOr<std::vector<Utterance>> Ask(const AskRequest& request) override;
  absl::StatusOr<RolloutResult> Rollout(const RolloutRequest& request) override;
  // UNIMPLEMENTED from a server without it (an older build, a Python agent) comes back as it is.
  absl::StatusOr<std::vector<RolloutResult>> RolloutBatch(const std::vector<RolloutRequest>& requests) override;

 private:
  std::unique_ptr<v1::Navigator::Stub> stub_;
  std::string token_;
  absl::Duration deadline_;
};

class GrpcGuide final : public GuidePort {
 public:
  GrpcGuide(std::shared_ptr<grpc::Channel> channel, std::string token, absl::Duration deadline = absl::Seconds(60));
  absl::StatusOr<v1::AgentInfo> Describe() override;
  absl::StatusOr<std::vector<Utterance>> Answer(const AnswerRequest& request) override;
  // The session state an answer returns (AnswerResponse.session_state: the guide's read counted) is
  // handed to `states` (the game's simulator port), so the game's next call carries the count. Not owned.
  void set_state_sink(SimulatorPort* states) { states_ = states; }

 private:
  SimulatorPort* states_ = nullptr;
  std::unique_ptr<v1::Guide::Stub> stub_;
  std::string token_;
  absl::Duration deadline_;
};

// Every episode of `split` (empty: all) that `token` may list, paging through ListEpisodes of a
// Simulator or a Coordinator stub.
template <typename Stub>
absl::StatusOr<std::vector<v1::Episode>> ListAllEpisodes(Stub* stub, const std::string& token, const std::string& split) {
  std::vector<v1::Episode> out;
  v1::ListEpisodesRequest req;
  req.set_split(split);
  req.set_page_size(1000);
  while (true) {
    grpc::ClientContext context;
    rpc::PrepareCall(&context, token, absl::Seconds(30));
    v1::ListEpisodesResponse page;
    const grpc::Status st = stub->ListEpisodes(&context, req, &page);
    if (!st.ok()) return rpc::FromGrpc(st, "ListEpisodes");
    out.insert(out.end(), page.episodes().begin(), page.episodes().end());
    if (page.next_page_token().empty()) return out;
    req.set_page_token(page.next_page_token());
  }
}

}  // namespace navchat::engine

#endif  // NAVCHAT_ENGINE_GRPC_PORTS_H_
