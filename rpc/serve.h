// What every navchat gRPC server process shares: listening (plaintext or TLS), limits, health checking
// and reflection, the {"listening": ...} line on stdout, and a graceful stop on SIGTERM/SIGINT.
#ifndef NAVCHAT_RPC_SERVE_H_
#define NAVCHAT_RPC_SERVE_H_

#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "absl/time/time.h"
#include "grpcpp/grpcpp.h"

namespace navchat::rpc {

struct ListenOptions {
  std::string address = "127.0.0.1:0";
  int max_message_bytes = 4 << 20;
  int max_threads = 64;
  std::string tls_cert_file, tls_key_file, tls_client_ca_file;  // PEM; see docs/protocol.md
  // SO_REUSEPORT: off, so a second server on a port another process holds fails to start instead of
  // listening beside it.
  bool reuse_port = false;
};

// Plaintext, TLS, or mutual TLS from the options; InvalidArgument naming the flag for a bad file.
absl::StatusOr<std::shared_ptr<grpc::ServerCredentials>> ServerCredentials(const ListenOptions& options);

// Builds and starts a server with `services` (not owned), health checking and reflection on.
// Unavailable naming the address when it cannot listen there (for one, a port in use).
absl::StatusOr<std::unique_ptr<grpc::Server>> StartGrpcServer(const ListenOptions& options,
                                                              const std::vector<grpc::Service*>& services, int* port);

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
// Prints {"listening": "HOST:PORT"} (with `extra` JSON members), waits for a stop signal, shuts `server`
// down giving in-flight calls `grace`, and returns once it has stopped.
void ServeUntilSignalled(grpc::Server* server, const std::string& address, int port, absl::Duration grace,
                         const std::string& extra_json = "");
// The same for a server object of another kind: `shutdown(grace)` on the signal, `wait()` until it stops.
void ServeUntilSignalled(const std::function<void(absl::Duration)>& shutdown, const std::function<void()>& wait,
                         const std::string& address, int port, absl::Duration grace, const std::string& extra_json = "");

}  // namespace navchat::rpc

#endif  // NAVCHAT_RPC_SERVE_H_
