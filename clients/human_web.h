// `navchat human web`: one page for both seats of games between people and agents, served over HTTP
// (rpc/http_front.h: bounded requests, then cpp-httplib's routing). The server runs each game on the GameEngine itself, like `navchat eval` without a
// coordinator: the simulator under the navigator credential, agent seats over gRPC (navchat-navigator,
// navchat-guide), person seats as human.h ports whose prompts wait for the page.
//
// A host link (printed at start, carrying the host token) creates games and lists them; each person
// seat of a game has its own join link with a random seat token, which opens that seat only. The page
// long-polls GET /api/state (the seat's view, changed versions only) and posts the person's consent, moves,
// questions, answers and post-game ratings to POST /api/act. A game is a queue of episodes the same two
// seats play in turn; each person consents first, and rates their partner after each episode (a line
// of the log beside the record). The navigator seat's responses are built from the public view alone: no
// planner view, no goal room, no viewpoint ids. A seat with a prompt left unanswered for --idle-seconds
// ends its game as abandoned (the record is still written). docs/human.md has the API.
#ifndef NAVCHAT_CLIENTS_HUMAN_WEB_H_
#define NAVCHAT_CLIENTS_HUMAN_WEB_H_

#include <memory>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "absl/time/time.h"
#include "grpcpp/grpcpp.h"
#include "navchat/v1/agents.pb.h"
#include "simulator/episode.h"
#include "simulator/world.h"

namespace navchat::clients::human {

struct WebOptions {
  std::string host = "127.0.0.1";
  int port = 8080;                                    // 0: any free port
  std::string tls_cert_file, tls_key_file;            // PEM: HTTPS only
  std::string tls_client_ca_file;                     // PEM: browsers must present a certificate it signed
  // Host header values the page answers to (DNS rebinding): names or addresses, the port ignored.
  std::vector<std::string> allowed_hosts = {"localhost", "127.0.0.1", "::1"};
  std::shared_ptr<const sim::World> world;            // the simulator's scenes (for views and maps)
  std::shared_ptr<grpc::Channel> simulator;
  std::shared_ptr<grpc::Channel> navigator, guide;    // agent seats; null: only a person can take it
  // More agents the host may choose per seat (each serving another policy); listed by GET /api/agents.
  std::vector<std::shared_ptr<grpc::Channel>> more_navigators, more_guides;
  // The episodes' goals, for the end screen's reveal (the goal room and the shortest path); an episode
  // not here is revealed from the world's game set-ups when they name one goal room, else not at all.
  std::vector<sim::Episode> goals;
  std::string navigator_token;                        // owns the sessions; the agents' caller credential
  std::string guide_token, guide_name = "guide";      // reads the planner view for a person guide
  std::string evaluator_token;                        // scores finished games; empty: none
  std::string log_path;                               // every record appended (JSON lines); empty: none
  absl::Duration idle = absl::Minutes(5);             // a prompt unanswered this long abandons the game
  absl::Duration agent_deadline = absl::Seconds(120);
  int max_games = 8;                                  // running at once
  v1::GameOptions game;                               // N = 1 is enforced
};

class WebServer {
 public:
  // Listens and starts serving in the background. Unavailable naming the address when it cannot listen;
  // InvalidArgument naming the flag of a TLS file that cannot be used.
  static absl::StatusOr<std::unique_ptr<WebServer>> Start(WebOptions options);
  ~WebServer();  // Stop()
  // Running games' seats are abandoned, their records written, then the server stops.
  void Stop();
  int port() const;
  const std::string& host_token() const;

 private:
  struct Impl;
  explicit WebServer(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

}  // namespace navchat::clients::human

#endif  // NAVCHAT_CLIENTS_HUMAN_WEB_H_
