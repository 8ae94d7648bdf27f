// Regression tests of issue #30's gRPC weaknesses, each through a real simulator server on loopback:
// the guide held to the game (reads at one question, forks, stopped sessions), per-credential limits
// on client-held sessions and Play streams, malformed requests and token spellings.
#include <future>
#include <thread>

#include "absl/strings/str_replace.h"
#include "grpcpp/generic/generic_stub.h"
#include "tests/sim_server_fixture.h"

namespace navchat {
namespace {

using ::testing::HasSubstr;

class SecurityRegressionTest : public SimServerTest {};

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

}  // namespace
}  // namespace navchat
