// Dialogue games between a navigator and a guide on the simulator (the paper's Algorithm 1), with RMM
// branch rollouts: at a question, N questions, N answers to each, the N*N branches forked as simulator
// sessions and rolled out in parallel, the one the rule picks kept. Every agent and simulator call is
// retried with backoff while the other side is unavailable.
#ifndef NAVCHAT_CLIENTS_GAME_H_
#define NAVCHAT_CLIENTS_GAME_H_

#include <atomic>
#include <functional>
#include <memory>
#include <mutex>
#include <optional>
#include <string>

#include "absl/status/statusor.h"
#include "absl/time/time.h"
#include "grpcpp/grpcpp.h"
#include "navchat/v1/agents.grpc.pb.h"
#include "navchat/v1/simulator.grpc.pb.h"

namespace navchat::clients {

struct GameEndpoints {
  std::shared_ptr<grpc::Channel> simulator, navigator, guide;
  std::string navigator_token;  // owns the game's sessions; the navigator agent acts with it
  std::string guide_name;       // the guide credential's name, which every session names
};

// While a call fails UNAVAILABLE (the agent or simulator is down or restarting), it is tried again after
// `first_backoff`, doubling up to `max_backoff`, until `give_up_after` has passed.
struct RetryPolicy {
  absl::Duration first_backoff = absl::Milliseconds(100);
  absl::Duration max_backoff = absl::Seconds(2);
  absl::Duration give_up_after = absl::Seconds(30);
  absl::Duration call_deadline = absl::Seconds(60);
};

// Options with their defaults filled in; InvalidArgument naming the field when out of range.
absl::StatusOr<v1::GameOptions> NormalizeGameOptions(const v1::GameOptions& options);

class GameRunner {
 public:
  GameRunner(GameEndpoints endpoints, RetryPolicy retry = {});

  // Plays `episode` (its id, scan and target; its history is not read). `score_token` is the
  // credential the final Score (and the progress rule's) is asked with: an evaluator gets the score,
  // anyone else gets score_error.
  absl::StatusOr<v1::GameRecord> Play(const v1::Episode& episode, const v1::GameOptions& options,
                                      const std::string& score_token);
  // Describe of both agents.
  absl::StatusOr<v1::CoordinatorInfo> Describe();
  // Calls made by every game so far, and the time spent waiting on each service (for throughput
  // breakdowns).
  struct Usage {
    std::atomic<int64_t> simulator_calls{0}, navigator_calls{0}, guide_calls{0};
    std::atomic<int64_t> simulator_us{0}, navigator_us{0}, guide_us{0};
    std::atomic<int64_t> ask_calls{0}, ask_us{0};  // the navigator's Ask calls, part of navigator_*
  };
  const Usage& usage() const { return usage_; }

 private:
  class Game;
  GameEndpoints endpoints_;
  RetryPolicy retry_;
  std::unique_ptr<v1::Simulator::Stub> sim_;
  std::unique_ptr<v1::Navigator::Stub> navigator_;
  std::unique_ptr<v1::Guide::Stub> guide_;
  Usage usage_;
  std::mutex info_mu_;
  std::optional<v1::CoordinatorInfo> info_;  // Describe's, once it has answered
};

}  // namespace navchat::clients

#endif  // NAVCHAT_CLIENTS_GAME_H_
