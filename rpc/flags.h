// The command-line flags every navchat server and client shares (CLI11): listening, TLS, health,
// metrics and stopping for servers; TLS (CA and client certificate) for clients.
#ifndef NAVCHAT_RPC_FLAGS_H_
#define NAVCHAT_RPC_FLAGS_H_

#include <string>

#include "CLI/CLI.hpp"
#include "rpc/channel.h"
#include "rpc/serve.h"

namespace navchat::rpc {

struct StopFlags {
  double drain_seconds = 0;
  double grace_seconds = 5;
  StopOptions options() const { return {absl::Seconds(drain_seconds), absl::Seconds(grace_seconds)}; }
};

// --address (its default is listen->address), --max-message-bytes, --max-threads, --tls-cert, --tls-key,
// --tls-client-ca, --health-address, --metrics-address, --drain-seconds, --shutdown-grace-seconds.
void AddServerFlags(CLI::App& app, ListenOptions* listen, StopFlags* stop);

// --{prefix}tls-ca, --{prefix}tls-client-cert, --{prefix}tls-client-key for the connections to `what`
// (prefix "" or e.g. "sim-").
void AddClientTlsFlags(CLI::App& app, ChannelOptions* tls, const std::string& prefix, const std::string& what);

}  // namespace navchat::rpc

#endif  // NAVCHAT_RPC_FLAGS_H_
