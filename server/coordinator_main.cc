// navchat-coordinator: plays games between a navigator and a guide agent on a simulator, for remote
// callers (Coordinator service). Prints {"listening": "HOST:PORT"} once serving; SIGTERM/SIGINT stop it.
#include <iostream>

#include <spdlog/sinks/stdout_color_sinks.h>
#include <spdlog/spdlog.h>

#include "CLI/CLI.hpp"
#include "rpc/channel.h"
#include "rpc/flags.h"
#include "rpc/serve.h"
#include "server/coordinator_service.h"

namespace {

int Fail(const absl::Status& status) {
  std::cerr << "navchat-coordinator: " << status.message() << '\n';
  return 1;
}

}  // namespace

int main(int argc, char** argv) {
  namespace rpc = navchat::rpc;
  CLI::App app{"navchat-coordinator: dialogue games and RMM branch rollouts between agent servers (gRPC)"};
  rpc::ListenOptions listen;
  listen.address = "127.0.0.1:50054";
  std::string sim = "127.0.0.1:50051", navigator = "127.0.0.1:50052", guide = "127.0.0.1:50053";
  std::string token, token_file, guide_name = "guide", log_level = "info";
  rpc::ChannelOptions tls;
  int max_concurrency = 32;
  double call_deadline_seconds = 60;
  rpc::StopFlags stop;
  rpc::AddServerFlags(app, &listen, &stop);
  app.add_option("--sim", sim, "the simulator")->capture_default_str();
  app.add_option("--navigator", navigator, "the navigator agent")->capture_default_str();
  app.add_option("--guide", guide, "the guide agent")->capture_default_str();
  app.add_option("--navigator-token", token, "the navigator credential that owns the games' sessions");
  app.add_option("--navigator-token-file", token_file, "the same, from a file");
  app.add_option("--guide-name", guide_name, "the guide credential's name, which each session names")->capture_default_str();
  app.add_option("--call-deadline-seconds", call_deadline_seconds,
                 "each simulator or agent call's deadline; a call waits this long for a service that is restarting")
      ->capture_default_str();
  app.add_option("--max-concurrency", max_concurrency, "branch rollouts and answers in flight, over all games")
      ->capture_default_str();
  rpc::AddClientTlsFlags(app, &tls, "", "the simulator, navigator and guide");
  std::string callers_file;
  app.add_option("--credentials", callers_file,
                 "the simulator's credentials file: check callers here too (PlayGame: navigator or evaluator)");
  std::string token_key_file, game_token_key_file;
  int game_token_seconds = 3600;
  app.add_option("--game-token-key-file", game_token_key_file,
                 "the game-token key (navchat-sim --game-token-key-file): each game's navigator gets a token that "
                 "reaches that game's sessions only (and the guide answers on the game's forks only for the "
                 "coordinator's own); without it the navigator agent is called with --navigator-token");
  app.add_option("--token-key-file", token_key_file,
                 "refused: the simulator replicas' token key is theirs alone; use --game-token-key-file");
  app.add_option("--game-token-seconds", game_token_seconds, "how long a game's tokens are good for")
      ->capture_default_str()
      ->check(CLI::Range(10, 86400));
  app.add_option("--log-level", log_level)->capture_default_str();
  app.set_config("--config", "", "a TOML/INI file of these flags (flag = value)");
  CLI11_PARSE(app, argc, argv);
  if (!token_key_file.empty()) {
    return Fail(absl::InvalidArgumentError(
        "--token-key-file: no longer taken: the simulator replicas' token key signs session states and run ids, "
        "which a coordinator holding it could forge; give navchat-coordinator and navchat-sim "
        "--game-token-key-file, a key of its own, instead"));
  }
  if (navchat::rpc::CheckFlagsOnly("navchat-coordinator")) return 0;
  rpc::BlockStopSignals();
  spdlog::set_default_logger(spdlog::stderr_color_mt("navchat-coordinator"));
  spdlog::set_level(spdlog::level::from_str(log_level));
  absl::StatusOr<std::string> credential = rpc::ReadCredential(token, token_file, "navigator");
  if (!credential.ok()) return Fail(credential.status());
  token = *credential;
  if (token.empty()) return Fail(absl::InvalidArgumentError("--navigator-token or --navigator-token-file: required"));
  navchat::server::CoordinatorOptions options;
  for (auto [address, channel] : {std::pair{&sim, &options.simulator}, std::pair{&navigator, &options.navigator},
                                  std::pair{&guide, &options.guide}}) {
    auto c = rpc::MakeChannel(*address, tls);
    if (!c.ok()) return Fail(c.status());
    *channel = *c;
  }
  options.navigator_token = token;
  options.guide_name = guide_name;
  options.call_deadline = absl::Seconds(call_deadline_seconds);
  options.max_concurrency = max_concurrency;
  absl::StatusOr<std::shared_ptr<const rpc::Authenticator>> callers = rpc::LoadCallers(callers_file);
  if (!callers.ok()) return Fail(callers.status());
  options.callers = *callers;
  if (!game_token_key_file.empty()) {
    absl::StatusOr<navchat::server::GameTokenSigner> signer =
        navchat::server::GameTokenSigner::FromFile(game_token_key_file);
    if (!signer.ok()) return Fail(signer.status());
    options.game_signer = std::make_shared<const navchat::server::GameTokenSigner>(*std::move(signer));
  }
  options.game_token_ttl = absl::Seconds(game_token_seconds);
  navchat::server::CoordinatorService service(options);
  listen.metrics_services = {"navchat.v1.Coordinator"};
  auto server = rpc::Serving::Start(listen, {&service});
  if (!server.ok()) return Fail(server.status());
  service.AddMetrics((*server)->metrics());
  spdlog::info("coordinator on port {}: simulator {}, navigator {}, guide {}", (*server)->port(), sim, navigator, guide);
  rpc::ServeUntilSignalled(server->get(), listen.address, stop.options());
  return 0;
}
