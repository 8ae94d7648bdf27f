// Regression tests of issue #30's gRPC weaknesses, each through a real simulator server on loopback:
// the guide held to the game (reads at one question, forks, stopped sessions), per-credential limits
// on client-held sessions and Play streams, malformed requests and token spellings.
#include <cmath>
#include <future>
#include <thread>

#include <openssl/evp.h>
#include <openssl/hmac.h>

#include "absl/strings/escaping.h"
#include "absl/strings/match.h"
#include "absl/strings/str_replace.h"
#include "grpcpp/generic/generic_stub.h"
#include "engine/grpc_ports.h"
#include "rpc/serve.h"
#include "navchat/v1/session_token.pb.h"
#include "server/coordinator_service.h"
#include "tests/sim_server_fixture.h"

namespace navchat {
namespace {

using ::testing::HasSubstr;

// The simulator verifies game tokens with its own game-token key (the coordinator's), not the token key.
class SecurityRegressionTest : public SimServerTest {
 protected:
  void SetUp() override {
    game_tokens_ = std::make_shared<const server::GameTokenSigner>(game_signer_);
    Restart({});
  }
  const std::string game_key_ = std::string(32, 'g');
  server::GameTokenSigner game_signer_ = server::GameTokenSigner::FromKey(game_key_).value();
};

// A raw call of `method` with `bytes` as its request body; `out`: the response's bytes.
grpc::Status RawCall(const std::string& address, const std::string& method, const std::string& bytes,
                     const char* token, std::string* out = nullptr) {
  grpc::GenericStub stub(grpc::CreateChannel(address, grpc::InsecureChannelCredentials()));
  grpc::ClientContext context;
  context.AddMetadata("authorization", absl::StrCat("Bearer ", token));
  context.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(10));
  grpc::Slice slice(bytes);
  grpc::ByteBuffer request(&slice, 1), response;
  std::promise<grpc::Status> done;
  stub.UnaryCall(&context, method, grpc::StubOptions(), &request, &response,
                 [&](grpc::Status st) { done.set_value(std::move(st)); });
  grpc::Status st = done.get_future().get();
  if (out != nullptr && st.ok()) {
    std::vector<grpc::Slice> slices;
    (void)response.Dump(&slices);
    out->clear();
    for (const grpc::Slice& s : slices) out->append(reinterpret_cast<const char*>(s.begin()), s.size());
  }
  return st;
}

TEST_F(SecurityRegressionTest, RawGarbageProtobufIsInvalidArgumentNamingTheMethod) {
  // A truncated varint and a field of wire type 7: no ActRequest.
  for (const std::string garbage : {std::string("\xff\xff\xff\xff", 4), std::string("\x0f\x01\x02", 3)}) {
    const grpc::Status st = RawCall(address_, "/navchat.v1.Simulator/Act", garbage, kNav);
    EXPECT_EQ(st.error_code(), grpc::StatusCode::INVALID_ARGUMENT) << st.error_message();
    EXPECT_THAT(st.error_message(), HasSubstr("/navchat.v1.Simulator/Act"));
    EXPECT_THAT(st.error_message(), HasSubstr("not a valid protobuf"));
  }
  // The server keeps serving, and a well-formed raw call still works.
  EXPECT_TRUE(RawCall(address_, "/navchat.v1.Simulator/ListScenes", "", kNav).ok());
}

TEST_F(SecurityRegressionTest, TokensAcceptOnlyTheUrlSafeUnpaddedSpellingTheServerWrote) {
  auto nav = As(kNav);
  // Session tokens: '+' and '/' for '-' and '_', and padding, spell the same bytes; each is refused.
  int tried = 0;
  for (int k = 0; k < 40 && tried < 2; ++k) {
    auto obs = nav.Start("0", "guide1");
    ASSERT_TRUE(obs.ok()) << obs.status();
    auto token = nav.Export(obs->session_id(), true);
    ASSERT_TRUE(token.ok()) << token.status();
    const std::string t = token->token();
    const size_t mac_at = t.rfind('.') + 1;
    const std::string mac = t.substr(mac_at);
    if (mac.find_first_of("-_") == std::string::npos) continue;  // the same text in both alphabets
    ++tried;
    const std::string standard = t.substr(0, mac_at) + absl::StrReplaceAll(mac, {{"-", "+"}, {"_", "/"}});
    for (const std::string& spelled : {standard, t + "="}) {
      auto resumed = nav.Resume(spelled);
      EXPECT_EQ(resumed.status().code(), absl::StatusCode::kInvalidArgument) << spelled;
      EXPECT_THAT(resumed.status().message(), HasSubstr("not base64url"));
    }
    EXPECT_TRUE(nav.Resume(t).ok());  // the token as written resumes
  }
  EXPECT_EQ(tried, 2) << "no token with '-' or '_' in its signature in 40";
  // Run ids alike.
  auto run = As(kEval).CreateRun("test");
  ASSERT_TRUE(run.ok()) << run.status();
  auto padded = nav.Start("test/0", "house-guide", run->run_id() + "=");  // accepted, it would start
  EXPECT_EQ(padded.status().code(), absl::StatusCode::kInvalidArgument) << padded.status();
  EXPECT_THAT(padded.status().message(), HasSubstr("not base64url"));
}

TEST_F(SecurityRegressionTest, TheGuideAnswersAtMostItsReadsAtOneQuestionNeverOnForksNorAfterStop) {
  auto nav = As(kNav), guide = As(kTrustedGuide);
  auto obs = nav.Start("0", "house-guide");
  ASSERT_TRUE(obs.ok()) << obs.status();
  const std::string id = obs->session_id();
  // A session started without rules: the server's bounds (4 reads at one question, RMM's N).
  for (int k = 0; k < 4; ++k) EXPECT_TRUE(guide.PlannerView(id).ok()) << k;
  auto fifth = guide.PlannerView(id);
  EXPECT_EQ(fifth.status().code(), absl::StatusCode::kResourceExhausted) << fifth.status();
  EXPECT_THAT(fifth.status().message(), HasSubstr("PlannerView: session"));
  EXPECT_THAT(fifth.status().message(), HasSubstr("answers_per_question"));
  // After an action, the next question.
  auto moved = nav.Act(id, v1::ACTION_LEFT);
  ASSERT_TRUE(moved.ok()) << moved.status();
  EXPECT_TRUE(guide.PlannerView(id).ok());
  // A fork is never answered for a navigator's own credential.
  auto forks = nav.Fork(id, 1);
  ASSERT_TRUE(forks.ok()) << forks.status();
  ASSERT_TRUE(nav.Act((*forks)[0].session_id(), v1::ACTION_LEFT).ok());
  auto on_fork = guide.PlannerView((*forks)[0].session_id());
  EXPECT_EQ(on_fork.status().code(), absl::StatusCode::kPermissionDenied) << on_fork.status();
  EXPECT_THAT(on_fork.status().message(), HasSubstr("is a fork"));
  // Nor a stopped session.
  ASSERT_TRUE(nav.Act(id, v1::ACTION_STOP).ok());
  auto stopped = guide.PlannerView(id);
  EXPECT_EQ(stopped.status().code(), absl::StatusCode::kFailedPrecondition) << stopped.status();
  EXPECT_THAT(stopped.status().message(), HasSubstr("has stopped"));
  // The oracle baseline (the teacher, open splits only) reads as before.
  auto open = nav.Start("0", "guide1");
  ASSERT_TRUE(open.ok());
  for (int k = 0; k < 10; ++k) EXPECT_TRUE(As(kOracle).PlannerView(open->session_id()).ok()) << k;
}

TEST_F(SecurityRegressionTest, ClientHeldSessionsCountInTheirCredentialsLimitAndEvictOnlyItsOwn) {
  server::CoreOptions o;
  o.max_sessions = 20;
  o.max_sessions_per_principal = 10;
  Restart(o);
  auto nav = As(kNav), nav2 = As(kNav2);  // both keep their states (client-held)
  std::vector<std::string> theirs;
  for (int k = 0; k < 5; ++k) {
    auto obs = nav2.Start("0", "guide1");
    ASSERT_TRUE(obs.ok()) << obs.status();
    theirs.push_back(obs->session_id());
  }
  for (int k = 0; k < 30; ++k) ASSERT_TRUE(nav.Start("0", "guide1").ok()) << k;  // its own are evicted
  // nav1 holds its limit of 10, and nav2's 5 are all still here (a call without a state finds them).
  EXPECT_EQ(server_->core().num_sessions(), 15);
  auto plain2 = AsPlain(kNav2);
  for (const std::string& id : theirs) EXPECT_TRUE(plain2.Observe(id).ok()) << id;
  // A fork past the credential's limit evicts its own too, never the forked session.
  auto obs = nav.Start("0", "guide1");
  ASSERT_TRUE(obs.ok());
  auto forks = nav.Fork(obs->session_id(), 9);
  ASSERT_TRUE(forks.ok()) << forks.status();
  EXPECT_TRUE(AsPlain(kNav).Observe(obs->session_id()).ok());
  for (const std::string& id : theirs) EXPECT_TRUE(plain2.Observe(id).ok()) << id;
  // More than a credential's limit at once is refused.
  auto too_many = nav.Fork(obs->session_id(), 10);
  EXPECT_EQ(too_many.status().code(), absl::StatusCode::kResourceExhausted) << too_many.status();
}

TEST_F(SecurityRegressionTest, OneCredentialsPlayStreamsCannotStarveAnotherAtTheDefaultThreadCount) {
  auto nav = As(kNav), nav2 = As(kNav2);
  auto obs = nav.Start("0", "guide1");
  ASSERT_TRUE(obs.ok());
  // More idle streams than the server has threads (256 by default).
  std::vector<std::unique_ptr<sim_client::PlayStream>> streams;
  int open = 0, refused = 0;
  for (int k = 0; k < 300; ++k) {
    streams.push_back(nav.Play());
    auto step = streams.back()->Step(obs->session_id(), v1::ACTION_UNSPECIFIED);
    if (step.ok()) {
      ++open;
    } else {
      EXPECT_EQ(step.status().code(), absl::StatusCode::kResourceExhausted) << step.status();
      ++refused;
    }
  }
  EXPECT_GT(open, 0);
  EXPECT_LE(open, 32) << "one credential's streams are bounded";
  // The other credential is served: unary calls and a stream of its own; health says SERVING.
  auto scenes = nav2.ListScenes();
  EXPECT_TRUE(scenes.ok()) << scenes.status();
  auto theirs = nav2.Start("0", "guide1");
  ASSERT_TRUE(theirs.ok()) << theirs.status();
  auto stream2 = nav2.Play();
  EXPECT_TRUE(stream2->Step(theirs->session_id(), v1::ACTION_LEFT).ok());
  std::string health;  // grpc.health.v1.HealthCheckResponse{status: SERVING} is the bytes 08 01
  const grpc::Status checked = RawCall(address_, "/grpc.health.v1.Health/Check", "", kNav2, &health);
  ASSERT_TRUE(checked.ok()) << checked.error_message();
  EXPECT_EQ(health, std::string("\x08\x01", 2));
  EXPECT_TRUE(stream2->Finish().ok());
  for (auto& s : streams) (void)s->Finish();
}

TEST_F(SecurityRegressionTest, IdlePlayStreamsAreClosedAfterStreamIdleSeconds) {
  server::Server::Options so;
  so.streams.idle = absl::Seconds(1);
  Restart({}, so);
  auto nav = As(kNav);
  auto obs = nav.Start("0", "guide1");
  ASSERT_TRUE(obs.ok());
  auto busy = nav.Play(), idle = nav.Play();
  ASSERT_TRUE(busy->Step(obs->session_id(), v1::ACTION_UNSPECIFIED).ok());
  ASSERT_TRUE(idle->Step(obs->session_id(), v1::ACTION_UNSPECIFIED).ok());
  for (int k = 0; k < 6; ++k) {  // one request every 0.4 s keeps a stream open
    absl::SleepFor(absl::Milliseconds(400));
    ASSERT_TRUE(busy->Step(obs->session_id(), v1::ACTION_UNSPECIFIED).ok()) << k;
  }
  auto late = idle->Step(obs->session_id(), v1::ACTION_UNSPECIFIED);
  EXPECT_EQ(late.status().code(), absl::StatusCode::kCancelled) << late.status();
  EXPECT_TRUE(busy->Finish().ok());
}

// StartSession with the game's rules and (optionally) a coordinator game token, as `token`.
absl::StatusOr<v1::Observation> StartGame(const std::string& address, const char* token, const std::string& episode,
                                          const std::string& guide, v1::GameRules rules, const std::string& game = "") {
  auto stub = v1::Simulator::NewStub(grpc::CreateChannel(address, grpc::InsecureChannelCredentials()));
  grpc::ClientContext context;
  context.AddMetadata("authorization", absl::StrCat("Bearer ", token));
  context.AddMetadata("navchat-client-held", "1");
  v1::StartSessionRequest req;
  req.set_episode_id(episode);
  req.set_guide(guide);
  *req.mutable_rules() = rules;
  req.set_game_token(game);
  v1::StartSessionResponse out;
  grpc::Status st = stub->StartSession(&context, req, &out);
  if (!st.ok()) return rpc::FromGrpc(st);
  return out.observation();
}

v1::GameRules Rules(int ask_every, int max_exchanges, int answers) {
  v1::GameRules r;
  r.set_ask_every(ask_every);
  r.set_max_exchanges(max_exchanges);
  r.set_answers_per_question(answers);
  return r;
}

TEST_F(SecurityRegressionTest, TheGuideHoldsToTheRulesItsGameStartedWithAndTheCountTravelsInTheState) {
  auto bad = StartGame(address_, kNav, "0", "guide1", Rules(-1, 0, 0));
  EXPECT_EQ(bad.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(bad.status().message(), HasSubstr("StartSession: rules.ask_every"));
  auto obs = StartGame(address_, kNav, "0", "guide1", Rules(4, 2, 1));
  ASSERT_TRUE(obs.ok()) << obs.status();
  const std::string id = obs->session_id();
  auto nav = As(kNav);
  nav.Remember(id, obs->state());
  auto channel = grpc::CreateChannel(address_, grpc::InsecureChannelCredentials());
  engine::GrpcSimulator guide(channel, kGuide, absl::Seconds(10));
  guide.set_asker(kNav);
  guide.Remember(id, obs->state());
  ASSERT_TRUE(guide.PlannerView(id).ok());
  const std::string counted = guide.StateOf(id);
  auto twice = guide.PlannerView(id);
  EXPECT_EQ(twice.status().code(), absl::StatusCode::kResourceExhausted) << twice.status();
  for (int k = 0; k < 3; ++k) ASSERT_TRUE(nav.Act(id, v1::ACTION_LEFT).ok());
  guide.Remember(id, nav.StateOf(id));
  auto early = guide.PlannerView(id);
  EXPECT_EQ(early.status().code(), absl::StatusCode::kFailedPrecondition) << early.status();
  EXPECT_THAT(early.status().message(), HasSubstr("not at a question: 3 actions since the last answer"));
  ASSERT_TRUE(nav.Act(id, v1::ACTION_LEFT).ok());
  guide.Remember(id, nav.StateOf(id));
  EXPECT_TRUE(guide.PlannerView(id).ok());
  for (int k = 0; k < 4; ++k) ASSERT_TRUE(nav.Act(id, v1::ACTION_LEFT).ok());
  guide.Remember(id, nav.StateOf(id));
  auto third = guide.PlannerView(id);
  EXPECT_EQ(third.status().code(), absl::StatusCode::kResourceExhausted) << third.status();
  EXPECT_THAT(third.status().message(), HasSubstr("2 questions (max_exchanges)"));

  // On a replica that never saw the session, the guide's counted state keeps the count.
  Restart({});
  engine::GrpcSimulator other(grpc::CreateChannel(address_, grpc::InsecureChannelCredentials()), kGuide, absl::Seconds(10));
  other.set_asker(kNav);
  other.Remember(id, counted);
  auto again = other.PlannerView(id);
  EXPECT_EQ(again.status().code(), absl::StatusCode::kResourceExhausted) << again.status();
  // And a state from before the answer, sent where the count is held, does not give it back.
  other.Remember(id, obs->state());
  EXPECT_EQ(other.PlannerView(id).status().code(), absl::StatusCode::kResourceExhausted);
}

TEST_F(SecurityRegressionTest, AGameTokenReachesOnlyItsGamesSessionsAndOnlyTheCoordinatorsHearsForks) {
  const absl::Time now = absl::Now();
  const std::string coordinator = game_signer_.Sign({"game-1", true, now + absl::Hours(1)}, now);
  const std::string navigator = game_signer_.Sign({"game-1", false, now + absl::Hours(1)}, now);
  auto game = StartGame(address_, kNav, "0", "house-guide", Rules(1, 0, 0), coordinator);
  ASSERT_TRUE(game.ok()) << game.status();
  auto nav = As(kNav);
  auto elsewhere = nav.Start("0", "house-guide");  // the same credential's session of no game
  ASSERT_TRUE(elsewhere.ok());
  auto scoped = As(navigator.c_str());
  scoped.Remember(game->session_id(), game->state());
  EXPECT_TRUE(scoped.Act(game->session_id(), v1::ACTION_LEFT).ok());
  auto other = scoped.Observe(elsewhere->session_id());
  EXPECT_EQ(other.status().code(), absl::StatusCode::kPermissionDenied) << other.status();
  EXPECT_THAT(other.status().message(), HasSubstr("not a session of the game"));
  EXPECT_EQ(scoped.Start("0", "house-guide").status().code(), absl::StatusCode::kPermissionDenied);
  // Only the coordinator's own token of a game starts its sessions.
  EXPECT_EQ(StartGame(address_, kNav, "0", "house-guide", {}, navigator).status().code(),
            absl::StatusCode::kPermissionDenied);
  // Altered or foreign tokens are refused.
  std::string altered = navigator;
  altered[5] = altered[5] == 'A' ? 'B' : 'A';
  EXPECT_EQ(As(altered.c_str()).Observe(game->session_id()).status().code(), absl::StatusCode::kUnauthenticated);
  const std::string expired = game_signer_.Sign({"game-1", false, now - absl::Seconds(5)}, now - absl::Hours(1));
  auto late = As(expired.c_str()).Observe(game->session_id());
  EXPECT_EQ(late.status().code(), absl::StatusCode::kUnauthenticated) << late.status();
  EXPECT_THAT(late.status().message(), HasSubstr("expired"));

  // A fork of the game: the guide answers on it for the coordinator's token only.
  nav.Remember(game->session_id(), scoped.StateOf(game->session_id()));
  auto forks = nav.Fork(game->session_id(), 1);
  ASSERT_TRUE(forks.ok()) << forks.status();
  const std::string fork = (*forks)[0].session_id();
  auto channel = grpc::CreateChannel(address_, grpc::InsecureChannelCredentials());
  for (const auto& [asker, code] : std::vector<std::pair<std::string, absl::StatusCode>>{
           {navigator, absl::StatusCode::kPermissionDenied}, {kNav, absl::StatusCode::kPermissionDenied},
           {coordinator, absl::StatusCode::kOk}, {kNav2, absl::StatusCode::kPermissionDenied},
           {"no-such-token", absl::StatusCode::kUnauthenticated}}) {
    engine::GrpcSimulator guide(channel, kTrustedGuide, absl::Seconds(10));
    guide.set_asker(asker);
    guide.Remember(fork, (*forks)[0].state());
    EXPECT_EQ(guide.PlannerView(fork).status().code(), code) << asker << ": " << guide.PlannerView(fork).status();
  }
}

// "<prefix>.<payload>.<mac>" with mac = HMAC-SHA256(key, "<prefix>.<payload>"): how the replicas sign
// session states ("v1") and run ids ("r1"), and how a game token ("g1") was signed when the coordinator
// held the replicas' key. Built here by hand, as a forger holding `key` would.
std::string HmacSigned(const std::string& key, absl::string_view prefix, const std::string& payload) {
  const std::string signed_part = absl::StrCat(prefix, ".", absl::WebSafeBase64Escape(payload));
  unsigned char mac[EVP_MAX_MD_SIZE];
  unsigned int len = 0;
  HMAC(EVP_sha256(), key.data(), static_cast<int>(key.size()), reinterpret_cast<const unsigned char*>(signed_part.data()),
       signed_part.size(), mac, &len);
  return absl::StrCat(signed_part, ".", absl::WebSafeBase64Escape(std::string(reinterpret_cast<char*>(mac), len)));
}

std::string ForgedGameToken(const std::string& key, const std::string& game, bool coordinator) {
  v1::GameToken t;
  t.set_version(1);
  t.set_game(game);
  t.set_coordinator(coordinator);
  t.set_issued_unix(absl::ToUnixSeconds(absl::Now()));
  t.set_expires_unix(absl::ToUnixSeconds(absl::Now() + absl::Hours(1)));
  return HmacSigned(key, "g1", t.SerializeAsString());
}

TEST_F(SecurityRegressionTest, AGameTokenSignedWithTheReplicasTokenKeyIsNoGameToken) {
  const std::string replicas_key(32, 'k');  // the fixture's --token-key-file
  auto nav = As(kNav);
  auto elsewhere = nav.Start("0", "house-guide");
  ASSERT_TRUE(elsewhere.ok());
  // Signed with the replicas' key, as the coordinator signed them when it held that key: refused.
  for (bool with_game_key : {true, false}) {
    if (!with_game_key) {  // a simulator with no game-token key verifies none, and names the flag
      game_tokens_ = nullptr;
      Restart({});
      elsewhere = As(kNav).Start("0", "house-guide");
      ASSERT_TRUE(elsewhere.ok());
    }
    const char* why = with_game_key ? "signature does not match" : "start it with --game-token-key-file";
    auto started = StartGame(address_, kNav, "0", "house-guide", Rules(1, 0, 0),
                             ForgedGameToken(replicas_key, "game-1", true));
    EXPECT_EQ(started.status().code(), absl::StatusCode::kUnauthenticated) << started.status();
    EXPECT_THAT(started.status().message(), HasSubstr(why));
    const std::string navigator = ForgedGameToken(replicas_key, "game-1", false);
    auto reach = As(navigator.c_str()).Observe(elsewhere->session_id());
    EXPECT_EQ(reach.status().code(), absl::StatusCode::kUnauthenticated) << reach.status();
    EXPECT_THAT(reach.status().message(), HasSubstr(why));
  }
  // Domain separation: the game key's own bytes, used as a replica signs, make no game token either.
  game_tokens_ = std::make_shared<const server::GameTokenSigner>(game_signer_);
  Restart({});
  auto forged = StartGame(address_, kNav, "0", "house-guide", {}, ForgedGameToken(game_key_, "game-1", true));
  EXPECT_EQ(forged.status().code(), absl::StatusCode::kUnauthenticated) << forged.status();
  const absl::Time now = absl::Now();
  const std::string minted = game_signer_.Sign({"game-1", true, now + absl::Hours(1)}, now);
  EXPECT_TRUE(StartGame(address_, kNav, "0", "house-guide", {}, minted).ok());
  // And a game token's signature under the replicas' key verifies as none.
  EXPECT_FALSE(server::GameTokenSigner::FromKey(replicas_key)->Verify(ForgedGameToken(replicas_key, "g", false), now).ok());
}

TEST_F(SecurityRegressionTest, TheCoordinatorsKeySignsNoSessionStateOrRunId) {
  // What navchat-coordinator is given to mint game tokens, used as the replicas sign states and run ids.
  auto signer = server::TokenSigner::FromKey(game_key_);
  ASSERT_TRUE(signer.ok());
  auto nav = As(kNav);
  auto obs = nav.Start("0", "guide1");
  ASSERT_TRUE(obs.ok());
  auto exported = nav.Export(obs->session_id());
  ASSERT_TRUE(exported.ok()) << exported.status();
  auto snapshot = signer_.Verify(exported->token(), absl::Now());
  ASSERT_TRUE(snapshot.ok()) << snapshot.status();
  snapshot->viewpoint = snapshot->trajectory.front() == snapshot->viewpoint ? goal_ids_.front() : snapshot->viewpoint;
  snapshot->trajectory = {snapshot->viewpoint};  // the session moved to the goal, as a forger would have it
  const absl::Time now = absl::Now();
  auto resumed = nav.Resume(signer->Sign(*snapshot, now, now + absl::Hours(1)));
  EXPECT_EQ(resumed.status().code(), absl::StatusCode::kInvalidArgument) << resumed.status();
  EXPECT_THAT(resumed.status().message(), HasSubstr("signature does not match"));
  // A run id for the hidden split, minted with the coordinator's key, starts no session of it.
  const std::string run = signer->SignRun({"", "test", "eval", now, 80, true}, "nonce-1");
  auto hidden = As(kNav).Start("0", "guide1", run);
  EXPECT_EQ(hidden.status().code(), absl::StatusCode::kInvalidArgument) << hidden.status();
  EXPECT_THAT(hidden.status().message(), HasSubstr("signature does not match"));
}

// Navigator and Guide agents that keep the bearer tokens they were called with; the navigator stops.
class RecordingAgents final : public v1::Navigator::Service, public v1::Guide::Service {
 public:
  explicit RecordingAgents(std::string sim) : sim_(std::move(sim)) {}
  grpc::Status Ask(grpc::ServerContext* c, const v1::AskRequest*, v1::AskResponse* out) override {
    Keep(c, &nav_tokens);
    out->add_questions()->set_text("where?");
    return grpc::Status::OK;
  }
  grpc::Status Rollout(grpc::ServerContext* c, const v1::RolloutRequest* req, v1::RolloutResponse* out) override {
    const std::string token = Keep(c, &nav_tokens);
    auto sim = sim_client::SimClient::Connect(sim_, token);
    sim.Remember(req->session_id(), req->session_state());
    auto stopped = sim.Act(req->session_id(), v1::ACTION_STOP);
    if (!stopped.ok()) return rpc::ToGrpc(stopped.status());
    out->add_actions(v1::ACTION_STOP);
    out->add_log_probs(0);
    *out->add_observations() = *stopped;
    out->set_stopped(true);
    return grpc::Status::OK;
  }
  grpc::Status Answer(grpc::ServerContext* c, const v1::AnswerRequest*, v1::AnswerResponse* out) override {
    Keep(c, &guide_tokens);
    out->add_answers()->set_text("go on");
    return grpc::Status::OK;
  }
  grpc::Status Describe(grpc::ServerContext* c, const v1::DescribeRequest*, v1::AgentInfo* info) override {
    Keep(c, &describe_tokens);
    info->set_policy("recording");
    return grpc::Status::OK;
  }
  absl::Mutex mu;
  std::vector<std::string> nav_tokens, guide_tokens, describe_tokens;

 private:
  std::string Keep(grpc::ServerContext* c, std::vector<std::string>* into) {
    std::string token = rpc::BearerToken(c, "test", "").value_or("");
    absl::MutexLock lock(&mu);
    into->push_back(token);
    return token;
  }
  std::string sim_;
};

TEST_F(SecurityRegressionTest, ACoordinatorsNavigatorGetsATokenOfItsGameOnlyAndPlayGameRefusesNanTemperature) {
  auto nav = As(kNav);
  auto mine = nav.Start("0", "guide1");  // the coordinator credential's session of another game
  ASSERT_TRUE(mine.ok());
  RecordingAgents agents(address_);
  int agents_port = 0;
  auto agents_server = rpc::StartGrpcServer({}, {static_cast<v1::Navigator::Service*>(&agents),
                                                 static_cast<v1::Guide::Service*>(&agents)}, &agents_port);
  ASSERT_TRUE(agents_server.ok()) << agents_server.status();
  auto channel = [](const std::string& a) { return grpc::CreateChannel(a, grpc::InsecureChannelCredentials()); };
  server::CoordinatorOptions o;
  o.simulator = channel(address_);
  o.navigator = o.guide = channel(absl::StrCat("127.0.0.1:", agents_port));
  o.navigator_token = kNav;
  o.guide_name = "guide1";
  o.call_deadline = absl::Seconds(10);
  o.game_signer = std::make_shared<const server::GameTokenSigner>(game_signer_);
  server::CoordinatorService coordinator(o);
  int port = 0;
  auto coordinator_server = rpc::StartGrpcServer({}, {&coordinator}, &port);
  ASSERT_TRUE(coordinator_server.ok());
  auto stub = v1::Coordinator::NewStub(channel(absl::StrCat("127.0.0.1:", port)));
  auto play = [&](double temperature, v1::GameRecord* record) {
    grpc::ClientContext context;
    context.AddMetadata("authorization", absl::StrCat("Bearer ", kNav));
    v1::PlayGameRequest req;
    req.set_episode_id("0");
    req.mutable_options()->set_temperature(temperature);
    return stub->PlayGame(&context, req, record);
  };
  v1::GameRecord record;
  grpc::Status nan = play(std::nan(""), &record);
  EXPECT_EQ(nan.error_code(), grpc::StatusCode::INVALID_ARGUMENT) << nan.error_message();
  EXPECT_THAT(nan.error_message(), HasSubstr("PlayGame: options.temperature"));
  grpc::Status st = play(0, &record);
  ASSERT_TRUE(st.ok()) << st.error_message();
  EXPECT_EQ(record.end_reason(), "stopped");
  absl::MutexLock lock(&agents.mu);
  ASSERT_FALSE(agents.nav_tokens.empty());
  for (const std::string& t : agents.nav_tokens) {
    EXPECT_TRUE(absl::StartsWith(t, "g1.")) << "the navigator got the coordinator's credential";
    auto reach = As(t.c_str()).Observe(mine->session_id());
    EXPECT_EQ(reach.status().code(), absl::StatusCode::kPermissionDenied) << reach.status();
  }
  ASSERT_FALSE(agents.guide_tokens.empty());
  EXPECT_NE(agents.guide_tokens[0], agents.nav_tokens[0]) << "the guide is asked with the coordinator's own";
  // No call of the coordinator's to an agent, Describe included, carries its own navigator credential.
  ASSERT_FALSE(agents.describe_tokens.empty());
  for (const auto* calls : {&agents.nav_tokens, &agents.guide_tokens, &agents.describe_tokens}) {
    for (const std::string& t : *calls) EXPECT_NE(t, kNav) << "an agent got the coordinator's navigator credential";
  }
  coordinator_server.value()->Shutdown();
  agents_server.value()->Shutdown();
}

}  // namespace
}  // namespace navchat
