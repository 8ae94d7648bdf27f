// A small client over the Simulator stub: one method per RPC, absl::StatusOr results, the bearer
// token attached to every call, a per-call deadline. It keeps the last signed state of every session
// it has seen (Observation.state) and sends it with each call on that session, so any simulator
// replica sharing the token key serves the call, and a call gRPC retries on another replica after one
// failed is applied to the same state: once. Thread-safe (the stub is; the states have a mutex).
#ifndef NAVCHAT_SIM_CLIENT_SIM_CLIENT_H_
#define NAVCHAT_SIM_CLIENT_SIM_CLIENT_H_

#include <memory>
#include <string>
#include <vector>

#include "absl/container/flat_hash_map.h"
#include "absl/synchronization/mutex.h"

#include "absl/status/statusor.h"
#include "absl/time/time.h"
#include "grpcpp/grpcpp.h"
#include "navchat/v1/simulator.grpc.pb.h"
#include "rpc/channel.h"

namespace navchat::sim_client {

// A Play stream: one response per request, in order; per-step errors come back as statuses and
// leave the stream open. Not thread-safe.
class PlayStream {
 public:
  // ACTION_UNSPECIFIED observes.
  absl::StatusOr<v1::Observation> Step(const std::string& session_id, v1::Action action);
  // Half-closes and returns the stream's final status.
  absl::Status Finish();

 private:
  friend class SimClient;
  grpc::ClientContext context_;
  std::unique_ptr<grpc::ClientReaderWriter<v1::PlayRequest, v1::PlayResponse>> stream_;
  bool finished_ = false;
};

class SimClient {
 public:
  // `keep_states` false: no state is sent and the server holds the sessions as for a client that keeps
  // none (counted in the credential's limit, never dropped); one server only.
  SimClient(std::shared_ptr<grpc::Channel> channel, std::string token, absl::Duration deadline = absl::Seconds(30),
            bool keep_states = true);
  // A plaintext channel to `address` (loopback and tests).
  static SimClient Connect(const std::string& address, std::string token, bool keep_states = true);

  absl::StatusOr<v1::ListScenesResponse> ListScenes();
  absl::StatusOr<v1::ListEpisodesResponse> ListEpisodes(const std::string& split, int page_size = 0,
                                                        const std::string& page_token = "");
  absl::StatusOr<v1::Observation> Start(const std::string& episode_id, const std::string& guide = "",
                                        const std::string& run = "");
  absl::StatusOr<v1::Observation> Observe(const std::string& session_id);
  absl::StatusOr<v1::Observation> Act(const std::string& session_id, v1::Action action);
  absl::StatusOr<v1::ActBatchResponse> ActBatch(const v1::ActBatchRequest& request);
  absl::StatusOr<std::vector<v1::Observation>> Fork(const std::string& session_id, int count);
  absl::StatusOr<int> Close(const std::vector<std::string>& session_ids);
  absl::StatusOr<v1::PlannerViewResponse> PlannerView(const std::string& session_id, int hops = 0);
  absl::StatusOr<v1::Score> Score(const std::string& session_id);
  // An evaluation run of `split` (evaluators); max_actions 0: 80.
  absl::StatusOr<v1::Run> CreateRun(const std::string& split, int max_actions = 0);
  absl::StatusOr<v1::ExportSessionResponse> Export(const std::string& session_id, bool close = false);
  absl::StatusOr<v1::Observation> Resume(const std::string& token);
  absl::StatusOr<int> LoadEpisodes(const std::string& split, const std::string& json, bool hidden);
  // The stream lives until Finish() or destruction; no per-call deadline.
  std::unique_ptr<PlayStream> Play();

  // The session's last state seen here ("" when none), and a state learnt elsewhere (the engine hands
  // its sessions' states to the agents; an agent hands them back). Closing a session forgets it.
  std::string StateOf(const std::string& session_id) const;
  void Remember(const std::string& session_id, const std::string& state);

 private:
  struct States {
    mutable absl::Mutex mu;
    absl::flat_hash_map<std::string, std::string> by_session ABSL_GUARDED_BY(mu);
  };
  void Prepare(grpc::ClientContext* context) const;
  void Keep(const v1::Observation& o);
  std::shared_ptr<States> states_ = std::make_shared<States>();
  bool keep_states_ = true;
  std::unique_ptr<v1::Simulator::Stub> stub_;
  std::string token_;
  absl::Duration deadline_;
};

}  // namespace navchat::sim_client

#endif  // NAVCHAT_SIM_CLIENT_SIM_CLIENT_H_
