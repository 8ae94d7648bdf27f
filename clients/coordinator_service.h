// The Coordinator service (navchat-coordinator): plays games for remote callers. Sessions belong to the
// coordinator's own navigator credential; a game's score is asked for with the caller's credential, so
// only an evaluator caller gets one.
#ifndef NAVCHAT_CLIENTS_COORDINATOR_SERVICE_H_
#define NAVCHAT_CLIENTS_COORDINATOR_SERVICE_H_

#include <memory>
#include <string>

#include "absl/container/flat_hash_map.h"
#include "absl/synchronization/mutex.h"
#include "clients/game.h"

namespace navchat::clients {

// Every episode of every split the credential may list (paging through ListEpisodes), by id.
absl::StatusOr<std::vector<v1::Episode>> ListAllEpisodes(v1::Simulator::Stub* sim, const std::string& token,
                                                         const std::string& split);

class CoordinatorService final : public v1::Coordinator::Service {
 public:
  CoordinatorService(GameEndpoints endpoints, RetryPolicy retry);

  grpc::Status Describe(grpc::ServerContext*, const v1::DescribeRequest*, v1::CoordinatorInfo*) override;
  grpc::Status PlayGame(grpc::ServerContext*, const v1::PlayGameRequest*, v1::GameRecord*) override;
  grpc::Status ListEpisodes(grpc::ServerContext*, const v1::ListEpisodesRequest*, v1::ListEpisodesResponse*) override;

 private:
  absl::StatusOr<v1::Episode> FindEpisode(const std::string& id);
  GameEndpoints endpoints_;
  GameRunner runner_;
  std::unique_ptr<v1::Simulator::Stub> sim_;
  absl::Mutex mu_;
  absl::flat_hash_map<std::string, v1::Episode> episodes_ ABSL_GUARDED_BY(mu_);
};

}  // namespace navchat::clients

#endif  // NAVCHAT_CLIENTS_COORDINATOR_SERVICE_H_
