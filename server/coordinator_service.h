// The Coordinator service (navchat-coordinator): plays games for remote callers on the game engine,
// over gRPC ports to the simulator and the two agent servers. Sessions belong to the coordinator's own
// navigator credential; a game's score is asked for with the caller's credential, so only an
// evaluator caller gets one. Each game's session is started with the game's rules (the guide is held
// to them); with a game-token key each game also gets its own tokens (server/session_token.h
// GameTokenSigner): the navigator agent gets one that reaches only that game's sessions, the guide is
// asked with the coordinator's own for the game (which alone hears answers on the game's forks).
#ifndef NAVCHAT_SERVER_COORDINATOR_SERVICE_H_
#define NAVCHAT_SERVER_COORDINATOR_SERVICE_H_

#include <atomic>
#include <memory>
#include <string>
#include <vector>

#include "absl/container/flat_hash_map.h"
#include "absl/synchronization/mutex.h"
#include "absl/time/time.h"
#include "engine/executor.h"
#include "engine/game.h"
#include "rpc/auth.h"
#include "engine/grpc_ports.h"
#include "grpcpp/grpcpp.h"
#include "navchat/v1/agents.grpc.pb.h"
#include "rpc/metrics.h"
#include "server/session_token.h"

namespace navchat::server {

struct CoordinatorOptions {
  std::shared_ptr<grpc::Channel> simulator, navigator, guide;
  std::string navigator_token;  // owns the games' sessions; the navigator agent acts with it
  std::string guide_name = "guide";
  absl::Duration call_deadline = absl::Seconds(60);  // per simulator or agent call
  int max_concurrency = 32;     // branch rollouts and answers in flight, over all games
  // Set: the coordinator checks its callers itself — PlayGame needs a navigator or evaluator, CreateRun
  // an evaluator, ListEpisodes any credential (Describe is public); unset: the simulator alone checks them.
  std::shared_ptr<const rpc::Authenticator> callers;
  // The game-token key (never the replicas' token key): set, each game's agents get game-scoped tokens
  // instead of navigator_token (a participant-hosted navigator reaches only the game it plays).
  std::shared_ptr<const GameTokenSigner> game_signer;
  absl::Duration game_token_ttl = absl::Hours(1);
};

class CoordinatorService final : public v1::Coordinator::Service {
 public:
  explicit CoordinatorService(CoordinatorOptions options);

  grpc::Status Describe(grpc::ServerContext*, const v1::DescribeRequest*, v1::CoordinatorInfo*) override;
  grpc::Status PlayGame(grpc::ServerContext*, const v1::PlayGameRequest*, v1::GameRecord*) override;
  grpc::Status ListEpisodes(grpc::ServerContext*, const v1::ListEpisodesRequest*, v1::ListEpisodesResponse*) override;
  grpc::Status CreateRun(grpc::ServerContext*, const v1::CreateRunRequest*, v1::Run*) override;

  // Games played (by end reason, failed ones), branches rolled out and the engine's calls, on `metrics`
  // (null: none).
  void AddMetrics(rpc::RpcMetrics* metrics);

 private:
  absl::StatusOr<v1::Episode> FindEpisode(const std::string& id);
  CoordinatorOptions options_;
  std::unique_ptr<v1::Simulator::Stub> sim_;
  engine::GrpcSimulator simulator_;
  engine::GrpcNavigator navigator_;
  engine::GrpcGuide guide_;
  engine::Executor executor_;
  engine::GameEngine engine_;  // Describe; each game plays on its own engine over its own ports
  engine::Usage usage_;        // every game's port calls
  absl::Mutex mu_;
  absl::flat_hash_map<std::string, v1::Episode> episodes_ ABSL_GUARDED_BY(mu_);
  absl::flat_hash_map<std::string, int64_t> games_by_end_ ABSL_GUARDED_BY(mu_);
  std::atomic<int64_t> games_failed_{0}, branches_{0}, branch_choices_{0};
};

}  // namespace navchat::server

#endif  // NAVCHAT_SERVER_COORDINATOR_SERVICE_H_
