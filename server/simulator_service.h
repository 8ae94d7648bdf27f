// The Simulator gRPC service: authenticate, convert proto <-> domain, one call into SimulatorCore.
#ifndef NAVCHAT_SERVER_SIMULATOR_SERVICE_H_
#define NAVCHAT_SERVER_SIMULATOR_SERVICE_H_

#include <memory>
#include <string>
#include <thread>

#include "absl/container/flat_hash_map.h"
#include "absl/synchronization/mutex.h"
#include "absl/synchronization/notification.h"

#include "grpcpp/grpcpp.h"
#include "navchat/v1/simulator.grpc.pb.h"
#include "server/auth.h"
#include "rpc/metrics.h"
#include "rpc/serve.h"
#include "server/session_token.h"
#include "server/simulator_core.h"

namespace navchat::server {

using rpc::RpcMetrics;

// Bounds on open Play streams: each holds a server thread while open, so one credential's streams must
// not take the threads other credentials' calls need.
struct StreamLimits {
  int per_credential = 0;  // open at once per credential (0: --max-threads / 8)
  int total = 0;           // open at once in all (0: --max-threads / 2)
  absl::Duration idle = absl::Minutes(5);  // a stream with no request this long is closed (CANCELLED)
};

class SimulatorService final : public navchat::v1::Simulator::Service {
 public:
  // The RPC names, in the order RpcMetrics counts them.
  static std::vector<std::string> MethodNames();

  // `game_tokens`: the key game tokens are verified with (--game-token-key-file); null: every game token
  // is refused (UNAUTHENTICATED).
  SimulatorService(SimulatorCore* core, const Authenticator* auth, const TokenSigner* signer, RpcMetrics* metrics,
                   absl::Duration token_ttl, StreamLimits streams = {}, const GameTokenSigner* game_tokens = nullptr)
      : core_(core), auth_(auth), signer_(signer), game_tokens_(game_tokens), metrics_(metrics), token_ttl_(token_ttl),
        streams_(streams) {}

  // Cancels the Play streams idle longer than StreamLimits::idle; returns how many.
  int CloseIdleStreams();
  int open_streams() const;

  grpc::Status ListScenes(grpc::ServerContext*, const v1::ListScenesRequest*, v1::ListScenesResponse*) override;
  grpc::Status ListEpisodes(grpc::ServerContext*, const v1::ListEpisodesRequest*, v1::ListEpisodesResponse*) override;
  grpc::Status StartSession(grpc::ServerContext*, const v1::StartSessionRequest*, v1::StartSessionResponse*) override;
  grpc::Status Observe(grpc::ServerContext*, const v1::ObserveRequest*, v1::ObserveResponse*) override;
  grpc::Status Act(grpc::ServerContext*, const v1::ActRequest*, v1::ActResponse*) override;
  grpc::Status ActBatch(grpc::ServerContext*, const v1::ActBatchRequest*, v1::ActBatchResponse*) override;
  grpc::Status Fork(grpc::ServerContext*, const v1::ForkRequest*, v1::ForkResponse*) override;
  grpc::Status Close(grpc::ServerContext*, const v1::CloseRequest*, v1::CloseResponse*) override;
  grpc::Status PlannerView(grpc::ServerContext*, const v1::PlannerViewRequest*, v1::PlannerViewResponse*) override;
  grpc::Status Score(grpc::ServerContext*, const v1::ScoreRequest*, v1::ScoreResponse*) override;
  grpc::Status CreateRun(grpc::ServerContext*, const v1::CreateRunRequest*, v1::Run*) override;
  grpc::Status Play(grpc::ServerContext*, grpc::ServerReaderWriter<v1::PlayResponse, v1::PlayRequest>*) override;
  grpc::Status ExportSession(grpc::ServerContext*, const v1::ExportSessionRequest*,
                             v1::ExportSessionResponse*) override;
  grpc::Status ResumeSession(grpc::ServerContext*, const v1::ResumeSessionRequest*,
                             v1::ResumeSessionResponse*) override;
  grpc::Status LoadEpisodes(grpc::ServerContext*, const v1::LoadEpisodesRequest*, v1::LoadEpisodesResponse*) override;

 private:
  enum Method : int;
  absl::StatusOr<Principal> Caller(const grpc::ServerContext* context) const;
  // A bearer token (no "Bearer "): a credential, or a game token of this server's game-token key.
  absl::StatusOr<Principal> PrincipalOf(absl::string_view token) const;
  // A game token verified with the game-token key; Unauthenticated naming the flag when there is none.
  absl::StatusOr<GameTokenSigner::Game> VerifyGame(absl::string_view token) const;
  // A Play stream's slot (ResourceExhausted past the limits), and its release.
  absl::Status OpenStream(const Principal& who, grpc::ServerContext* context);
  void CloseStream(const Principal& who, grpc::ServerContext* context);
  void TouchStream(grpc::ServerContext* context);
  // StartSession: the game's rules, and its game token verified (the caller's own coordinator token).
  absl::StatusOr<SessionView> StartOn(const Principal& who, const v1::StartSessionRequest& request);
  // Observe and Act after taking the request's `state` (AdoptState).
  absl::StatusOr<SessionView> ObserveOn(const Principal& who, const std::string& session_id, const std::string& state);
  absl::StatusOr<SessionView> ActOn(const Principal& who, const std::string& session_id, v1::Action action,
                                    const std::string& state);
  // A call's `state`: verified (signature, expiry, that it is `session_id`'s) and adopted by the core.
  absl::Status AdoptState(const std::string& session_id, const std::string& state) const;
  // Observation from a view, with its signed state when the view has a snapshot.
  void ToProto(const SessionView& v, v1::Observation* o) const;
  // The caller keeps its sessions' states (SimClient sends "navchat-client-held: 1").
  static bool ClientHeld(const grpc::ServerContext* context);
  absl::StatusOr<SessionView> Resume(const Principal& who, const std::string& token);
  // Authenticates, refuses a call whose deadline has passed, runs `body`, counts and logs the outcome.
  template <typename Body>
  grpc::Status Handle(Method method, grpc::ServerContext* context, Body&& body);

  SimulatorCore* core_;
  const Authenticator* auth_;
  const TokenSigner* signer_;             // session states and run ids (--token-key-file)
  const GameTokenSigner* game_tokens_;    // game tokens (--game-token-key-file); null: none verified
  RpcMetrics* metrics_;
  absl::Duration token_ttl_;
  StreamLimits streams_;
  mutable absl::Mutex streams_mu_;
  absl::flat_hash_map<std::string, int> streams_per_ ABSL_GUARDED_BY(streams_mu_);
  absl::flat_hash_map<grpc::ServerContext*, absl::Time> open_ ABSL_GUARDED_BY(streams_mu_);  // last request
};

// Owns the core, the service and the grpc::Server.
class Server {
 public:
  struct Options {
    // Address, limits, TLS, health and metrics ports (its `metrics` and `metrics_services` are the
    // server's own: every call is counted by its handler).
    rpc::ListenOptions listen;
    absl::Duration token_ttl = absl::Hours(24);
    StreamLimits streams;  // 0s resolved from listen.max_threads
    std::vector<grpc::Service*> extra_services;  // served beside Simulator (benchmark baselines); not owned
    // Verifies game tokens (--game-token-key-file, the coordinator's key); unset: game tokens are refused.
    std::shared_ptr<const GameTokenSigner> game_tokens;
  };
  // The core and authenticator are moved in; `bound_port` is set once started.
  static absl::StatusOr<std::unique_ptr<Server>> BuildAndStart(const Options& options,
                                                               std::unique_ptr<SimulatorCore> core,
                                                               Authenticator auth, TokenSigner signer);
  int port() const { return port_; }
  int metrics_port() const { return serving_->metrics_port(); }
  rpc::Serving* serving() { return serving_.get(); }
  const RpcMetrics& metrics() const { return *metrics_; }
  SimulatorCore& core() { return *core_; }
  // Stops accepting calls; in-flight calls finish within `deadline`.
  void Shutdown(absl::Duration deadline = absl::Seconds(5));
  void Wait() { serving_->Wait(); }
  ~Server();

 private:
  std::unique_ptr<SimulatorCore> core_;
  std::unique_ptr<Authenticator> auth_;
  std::unique_ptr<TokenSigner> signer_;
  std::shared_ptr<const GameTokenSigner> game_tokens_;
  std::unique_ptr<RpcMetrics> metrics_;
  std::unique_ptr<SimulatorService> service_;
  std::unique_ptr<rpc::Serving> serving_;
  absl::Notification stop_sweeper_;
  std::thread sweeper_;  // drops idle sessions now and then, so they do not wait for a limit
  std::thread reaper_;   // closes idle Play streams
  int port_ = 0;
};

}  // namespace navchat::server

#endif  // NAVCHAT_SERVER_SIMULATOR_SERVICE_H_
