// What every navchat gRPC server process shares: listening (plaintext or TLS), limits, health checking
// (also on a plaintext health-only port for probes) and reflection, /metrics, the {"listening": ...}
// line on stdout, and a stop on SIGTERM/SIGINT that first reports NOT_SERVING, drains, then stops.
#ifndef NAVCHAT_RPC_SERVE_H_
#define NAVCHAT_RPC_SERVE_H_

#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "absl/time/time.h"
#include "grpcpp/grpcpp.h"
#include "rpc/metrics.h"

namespace navchat::rpc {

struct ListenOptions {
  std::string address = "127.0.0.1:0";
  int max_message_bytes = 4 << 20;
  int max_threads = 256;  // a call needs a thread, and gRPC's pollers take some
  std::string tls_cert_file, tls_key_file, tls_client_ca_file;  // PEM; see docs/protocol.md
  // SO_REUSEPORT: off, so a second server on a port another process holds fails to start instead of
  // listening beside it.
  bool reuse_port = false;
  // > 0: connections are closed (gracefully) after this long, so long-lived clients re-resolve a DNS
  // target and reach replicas added since (an autoscaler's).
  int max_connection_age_seconds = 0;
  // A second, plaintext port serving only grpc.health.v1.Health (Kubernetes' gRPC probes speak no TLS).
  std::string health_address;
  // HOST:PORT serving /metrics over HTTP. With `metrics_services` (full names) every call of theirs is
  // counted by an interceptor; a server that counts its own calls passes `metrics` instead.
  std::string metrics_address;
  std::vector<std::string> metrics_services;
  RpcMetrics* metrics = nullptr;  // not owned
};

// How a server stops on SIGTERM: NOT_SERVING on its health service for `drain` (load balancers and
// probes stop sending), then in-flight calls get `grace` before they are cancelled.
struct StopOptions {
  absl::Duration drain = absl::ZeroDuration();
  absl::Duration grace = absl::Seconds(5);
};

// A started gRPC server with its health-only port and /metrics, from ListenOptions.
class Serving {
 public:
  // Unavailable naming the address that cannot be listened on; InvalidArgument for bad TLS files.
  static absl::StatusOr<std::unique_ptr<Serving>> Start(const ListenOptions& options,
                                                        const std::vector<grpc::Service*>& services);
  ~Serving();
  grpc::Server* server() const { return server_.get(); }
  int port() const { return port_; }
  int health_port() const { return health_port_; }
  int metrics_port() const;
  // The interceptor's counters (or the caller's `metrics`); null without metrics. Add extras before
  // the first scrape.
  RpcMetrics* metrics() const { return metrics_; }
  // Every service's health status, on both ports.
  void SetServing(bool serving);
  void Shutdown(absl::Duration grace);
  void Wait();
  // The members the {"listening": ...} line adds: , "health": "H:P", "metrics": "http://H:P/metrics".
  std::string ListeningJson() const;

 private:
  Serving() = default;
  std::unique_ptr<RpcMetrics> owned_metrics_;
  RpcMetrics* metrics_ = nullptr;
  std::unique_ptr<MetricsHttpServer> metrics_http_;
  std::unique_ptr<grpc::Server> server_, health_;
  std::string health_host_, metrics_host_;
  int port_ = 0, health_port_ = 0;
};

// Plaintext, TLS, or mutual TLS from the options; InvalidArgument naming the flag for a bad file.
absl::StatusOr<std::shared_ptr<grpc::ServerCredentials>> ServerCredentials(const ListenOptions& options);

// Builds and starts a server with `services` (not owned), health checking and reflection on.
// Unavailable naming the address when it cannot listen there (for one, a port in use).
// `intercepted`: counts every call (RpcMetrics::Interceptor); the other ListenOptions beyond the port's
// own (health, metrics) are Serving's.
absl::StatusOr<std::unique_ptr<grpc::Server>> StartGrpcServer(const ListenOptions& options,
                                                              const std::vector<grpc::Service*>& services, int* port,
                                                              RpcMetrics* intercepted = nullptr);

// The token of the call's "authorization: Bearer <token>"; Unauthenticated naming `rpc` and saying why the
// server needs it (`why`) when there is none.
absl::StatusOr<std::string> BearerToken(const grpc::ServerContext* context, absl::string_view rpc, absl::string_view why);

// The check-only mode of every navchat binary, for deploy manifests: call right after the flags parse.
// True when the environment sets NAVCHAT_CHECK_FLAGS (not "0"): it has printed
// {"flags": "ok", "program": PROGRAM} and the caller exits 0 without doing anything else.
bool CheckFlagsOnly(absl::string_view program);

// Call first in main(), before any thread starts: SIGTERM and SIGINT are then delivered to
// WaitThenShutdown only.
void BlockStopSignals();
// Prints {"listening": "HOST:PORT"} (with the health and metrics addresses and `extra` JSON members),
// waits for a stop signal, reports NOT_SERVING, waits `stop.drain`, shuts the server down giving
// in-flight calls `stop.grace`, and returns once it has stopped.
void ServeUntilSignalled(Serving* serving, const std::string& address, const StopOptions& stop,
                         const std::string& extra_json = "");

}  // namespace navchat::rpc

#endif  // NAVCHAT_RPC_SERVE_H_
