// The client side of every navchat connection: channels (plaintext or TLS, with gRPC's own retry
// policy and wait-for-ready), bearer credentials on each call, and credential files.
#ifndef NAVCHAT_RPC_CHANNEL_H_
#define NAVCHAT_RPC_CHANNEL_H_

#include <memory>
#include <string>

#include "absl/status/statusor.h"
#include "absl/time/time.h"
#include "grpcpp/grpcpp.h"

namespace navchat::rpc {

// How to reach a server: plaintext, or TLS with a CA to trust (and a client certificate when the
// server asks for one). PEM files.
struct ChannelOptions {
  std::string tls_ca_file;
  std::string tls_cert_file;
  std::string tls_key_file;
  // Calls wait (up to their deadline) for a server that is down or restarting instead of failing at
  // once, and a call that fails UNAVAILABLE is retried by gRPC (5 attempts, backoff 0.1 s doubling to
  // 2 s). Off: calls fail fast.
  bool wait_for_ready = true;
};

// The service config MakeChannel installs: round_robin over the target's addresses (a list, or a DNS
// name with many), skipping backends whose health service reports NOT_SERVING; the retry policy.
std::string ServiceConfigJson(const ChannelOptions& options);

// A channel to `target` (host:port, dns:///name:port, ipv4:a:p,b:p, ...). InvalidArgument naming the
// file when a PEM file cannot be read.
absl::StatusOr<std::shared_ptr<grpc::Channel>> MakeChannel(const std::string& target, const ChannelOptions& options = {});

// Waits up to `timeout` for the channel to connect; Unavailable naming `flag` and `target` when it does
// not (a name that resolves to nothing, or nothing listening there), instead of calls that wait out
// their deadlines.
absl::Status CheckConnects(const std::shared_ptr<grpc::Channel>& channel, const std::string& flag,
                           const std::string& target, absl::Duration timeout = absl::Seconds(15));

// The call's "authorization: Bearer <token>" and deadline.
void PrepareCall(grpc::ClientContext* context, const std::string& token, absl::Duration deadline);

// A credential: `token` itself, or read from `file` — a file holding the token alone, or `navchat up`'s
// tokens.json (its `role` entry). Errors name the file.
absl::StatusOr<std::string> ReadCredential(const std::string& token, const std::string& file, const std::string& role);

// A whole file; NotFound naming it.
absl::StatusOr<std::string> ReadTextFile(const std::string& path);

}  // namespace navchat::rpc

#endif  // NAVCHAT_RPC_CHANNEL_H_
