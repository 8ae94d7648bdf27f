// navchat-coordinator: plays games between a navigator and a guide agent on a simulator, for remote
// callers (Coordinator service). Prints {"listening": "HOST:PORT"} once serving; SIGTERM/SIGINT stop it.
#include <iostream>

#include <spdlog/sinks/stdout_color_sinks.h>
#include <spdlog/spdlog.h>

#include "CLI/CLI.hpp"
#include "clients/coordinator_service.h"
#include "clients/sim_client.h"
#include "server/serve.h"

namespace {

int Fail(const absl::Status& status) {
  std::cerr << "navchat-coordinator: " << status.message() << '\n';
  return 1;
}

}  // namespace

int main(int argc, char** argv) {
  namespace clients = navchat::clients;
  CLI::App app{"navchat-coordinator: dialogue games and RMM branch rollouts between agent servers (gRPC)"};
  navchat::server::ListenOptions listen;
  listen.address = "127.0.0.1:50054";
  std::string sim = "127.0.0.1:50051", navigator = "127.0.0.1:50052", guide = "127.0.0.1:50053";
  std::string token, token_file, guide_name = "guide", log_level = "info";
  clients::ChannelOptions tls;
  double retry_seconds = 30, grace_seconds = 5;
  app.add_option("--address", listen.address)->capture_default_str();
  app.add_option("--sim", sim, "the simulator")->capture_default_str();
  app.add_option("--navigator", navigator, "the navigator agent")->capture_default_str();
  app.add_option("--guide", guide, "the guide agent")->capture_default_str();
  app.add_option("--tls-ca", tls.tls_ca_file, "PEM CA of TLS upstreams");
  app.add_option("--navigator-token", token, "the navigator credential that owns the games' sessions");
  app.add_option("--navigator-token-file", token_file, "the same, from a file");
  app.add_option("--guide-name", guide_name, "the guide credential's name, which each session names")->capture_default_str();
  app.add_option("--retry-seconds", retry_seconds, "how long a call is retried while its service is unavailable")
      ->capture_default_str();
  app.add_option("--max-threads", listen.max_threads)->capture_default_str();
  app.add_option("--tls-cert", listen.tls_cert_file, "PEM certificate chain: serve TLS only");
  app.add_option("--tls-key", listen.tls_key_file, "PEM private key of --tls-cert");
  app.add_option("--shutdown-grace-seconds", grace_seconds)->capture_default_str();
  app.add_option("--log-level", log_level)->capture_default_str();
  app.set_config("--config", "", "a TOML/INI file of these flags (flag = value)");
  CLI11_PARSE(app, argc, argv);
  navchat::server::BlockStopSignals();
  spdlog::set_default_logger(spdlog::stderr_color_mt("navchat-coordinator"));
  spdlog::set_level(spdlog::level::from_str(log_level));
  absl::StatusOr<std::string> credential = clients::ReadCredential(token, token_file, "navigator");
  if (!credential.ok()) return Fail(credential.status());
  token = *credential;
  if (token.empty()) return Fail(absl::InvalidArgumentError("--navigator-token or --navigator-token-file: required"));
  clients::GameEndpoints endpoints;
  for (auto [address, channel] : {std::pair{&sim, &endpoints.simulator}, std::pair{&navigator, &endpoints.navigator},
                                  std::pair{&guide, &endpoints.guide}}) {
    auto c = clients::MakeChannel(*address, tls);
    if (!c.ok()) return Fail(c.status());
    *channel = *c;
  }
  endpoints.navigator_token = token;
  endpoints.guide_name = guide_name;
  clients::RetryPolicy retry;
  retry.give_up_after = absl::Seconds(retry_seconds);
  clients::CoordinatorService service(endpoints, retry);
  int port = 0;
  auto server = navchat::server::StartGrpcServer(listen, {&service}, &port);
  if (!server.ok()) return Fail(server.status());
  spdlog::info("coordinator on port {}: simulator {}, navigator {}, guide {}", port, sim, navigator, guide);
  navchat::server::ServeUntilSignalled(server->get(), listen.address, port, absl::Seconds(grace_seconds));
  return 0;
}
