// The Coordinator service (navchat-coordinator): plays games for remote callers. Sessions belong to the
// coordinator's own navigator credential; a game's score is asked for with the caller's credential, so
// only an evaluator caller gets one.
#ifndef NAVCHAT_CLIENTS_COORDINATOR_SERVICE_H_
#define NAVCHAT_CLIENTS_COORDINATOR_SERVICE_H_

#include <memory>
#include <string>

#include "absl/container/flat_hash_map.h"
#include "absl/strings/str_cat.h"
#include "absl/synchronization/mutex.h"
#include "clients/game.h"

namespace navchat::clients {

// Every episode of `split` (empty: all) the credential may list, paging through ListEpisodes of a
// Simulator or a Coordinator stub.
template <typename Stub>
absl::StatusOr<std::vector<v1::Episode>> ListAllEpisodes(Stub* stub, const std::string& token, const std::string& split) {
  std::vector<v1::Episode> out;
  v1::ListEpisodesRequest req;
  req.set_split(split);
  req.set_page_size(1000);
  while (true) {
    grpc::ClientContext context;
    context.AddMetadata("authorization", "Bearer " + token);
    context.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(30));
    v1::ListEpisodesResponse page;
    const grpc::Status st = stub->ListEpisodes(&context, req, &page);
    if (!st.ok()) {
      return absl::Status(static_cast<absl::StatusCode>(st.error_code()), absl::StrCat("ListEpisodes: ", st.error_message()));
    }
    out.insert(out.end(), page.episodes().begin(), page.episodes().end());
    if (page.next_page_token().empty()) return out;
    req.set_page_token(page.next_page_token());
  }
}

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
