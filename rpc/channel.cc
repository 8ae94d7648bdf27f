#include "rpc/channel.h"

#include <fstream>
#include <sstream>

#include "absl/strings/str_cat.h"
#include "absl/strings/strip.h"
#include "nlohmann/json.hpp"

namespace navchat::rpc {

absl::StatusOr<std::string> ReadTextFile(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return absl::NotFoundError(absl::StrCat(path, ": cannot read"));
  std::ostringstream text;
  text << in.rdbuf();
  return text.str();
}

std::string ServiceConfigJson(const ChannelOptions& options) {
  nlohmann::json method = {{"name", nlohmann::json::array({nlohmann::json::object()})}};
  if (options.wait_for_ready) {
    method["waitForReady"] = true;
    method["retryPolicy"] = {{"maxAttempts", 5},
                             {"initialBackoff", "0.1s"},
                             {"maxBackoff", "2s"},
                             {"backoffMultiplier", 2},
                             {"retryableStatusCodes", {"UNAVAILABLE"}}};
  }
  // Client-side health checking: a backend whose health service says NOT_SERVING (it is draining
  // after SIGTERM) gets no new calls.
  return nlohmann::json{{"loadBalancingConfig", {{{"round_robin", nlohmann::json::object()}}}},
                        {"healthCheckConfig", {{"serviceName", ""}}},
                        {"methodConfig", {method}}}
      .dump();
}

absl::Status CheckConnects(const std::shared_ptr<grpc::Channel>& channel, const std::string& flag,
                           const std::string& target, absl::Duration timeout) {
  if (channel->WaitForConnected(std::chrono::system_clock::now() + absl::ToChronoNanoseconds(timeout))) {
    return absl::OkStatus();
  }
  return absl::UnavailableError(absl::StrCat(flag, " ", target, ": cannot connect within ", absl::FormatDuration(timeout),
                                             " (does the name resolve? is a server listening there, with this TLS?)"));
}

absl::StatusOr<std::shared_ptr<grpc::Channel>> MakeChannel(const std::string& target, const ChannelOptions& options) {
  if (target.empty()) return absl::InvalidArgumentError("channel: empty target (expected host:port)");
  grpc::ChannelArguments args;
  args.SetMaxReceiveMessageSize(64 << 20);
  args.SetServiceConfigJSON(ServiceConfigJson(options));
  args.SetInt(GRPC_ARG_ENABLE_RETRIES, 1);
  // A restarted server is found again within a second, not after gRPC's default backoff of up to 2 min.
  args.SetInt(GRPC_ARG_INITIAL_RECONNECT_BACKOFF_MS, 100);
  args.SetInt(GRPC_ARG_MIN_RECONNECT_BACKOFF_MS, 100);
  args.SetInt(GRPC_ARG_MAX_RECONNECT_BACKOFF_MS, 1000);
  if (options.tls_ca_file.empty() && options.tls_cert_file.empty()) {
    return grpc::CreateCustomChannel(target, grpc::InsecureChannelCredentials(), args);
  }
  grpc::SslCredentialsOptions ssl;
  const std::pair<const std::string*, std::string*> files[] = {{&options.tls_ca_file, &ssl.pem_root_certs},
                                                               {&options.tls_cert_file, &ssl.pem_cert_chain},
                                                               {&options.tls_key_file, &ssl.pem_private_key}};
  for (const auto& [path, out] : files) {
    if (path->empty()) continue;
    absl::StatusOr<std::string> pem = ReadTextFile(*path);
    if (!pem.ok()) return absl::InvalidArgumentError(absl::StrCat("TLS: ", pem.status().message()));
    *out = *std::move(pem);
  }
  if (ssl.pem_cert_chain.empty() != ssl.pem_private_key.empty()) {
    return absl::InvalidArgumentError("TLS: a client certificate needs its key, and a key its certificate");
  }
  return grpc::CreateCustomChannel(target, grpc::SslCredentials(ssl), args);
}

void PrepareCall(grpc::ClientContext* context, const std::string& token, absl::Duration deadline) {
  context->AddMetadata("authorization", "Bearer " + token);
  context->set_deadline(std::chrono::system_clock::now() + absl::ToChronoMilliseconds(deadline));
}

absl::StatusOr<std::string> ReadCredential(const std::string& token, const std::string& file, const std::string& role) {
  if (file.empty()) return token;
  absl::StatusOr<std::string> text = ReadTextFile(file);
  if (!text.ok()) return text.status();
  nlohmann::json j = nlohmann::json::parse(*text, nullptr, false);
  if (j.is_object()) {
    if (!j.contains(role) || !j[role].is_string()) {
      return absl::InvalidArgumentError(absl::StrCat(file, ": no \"", role, "\" token"));
    }
    return j[role].get<std::string>();
  }
  return std::string(absl::StripAsciiWhitespace(*text));
}

}  // namespace navchat::rpc
