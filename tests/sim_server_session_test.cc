// End-to-end tests of the simulator server's stream, session tokens, admin loading, transport
// security, limits and metrics, through a real gRPC server on loopback.
#include <unistd.h>

#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>

#include "absl/strings/escaping.h"
#include "absl/strings/str_split.h"
#include "navchat/v1/session_token.pb.h"
#include "simulator/planner.h"
#include "tests/sim_server_fixture.h"

// Last: <resolv.h>, which httplib includes, defines _res, a name Eigen uses.
#include <httplib.h>

namespace navchat {
namespace {

using ::testing::HasSubstr;

TEST_F(SimServerTest, PlayStreamPlaysAnEpisodeAndReportsErrorsInBand) {
  auto nav = As(kNav), guide = As(kGuide), eval = As(kEval);
  auto obs = nav.Start("0", "guide1");
  ASSERT_TRUE(obs.ok()) << obs.status();
  const std::string id = obs->session_id();
  std::unique_ptr<sim_client::PlayStream> play = nav.Play();
  auto observed = play->Step(id, v1::ACTION_UNSPECIFIED);
  ASSERT_TRUE(observed.ok()) << observed.status();
  EXPECT_EQ(observed->viewpoint(), obs->viewpoint());
  // An error is one response; the stream goes on.
  auto missing = play->Step("no-such-session", v1::ACTION_LEFT);
  EXPECT_EQ(missing.status().code(), absl::StatusCode::kNotFound);
  EXPECT_THAT(missing.status().message(), HasSubstr("'no-such-session' not found"));
  auto bad = play->Step(id, static_cast<v1::Action>(9));
  EXPECT_EQ(bad.status().code(), absl::StatusCode::kInvalidArgument);
  int actions = 0;
  v1::Observation at = *observed;
  for (; actions < 80; ++actions) {
    auto plan = guide.PlannerView(id);
    ASSERT_TRUE(plan.ok()) << plan.status();
    if (plan->path_size() == 1) break;
    auto next = play->Step(id, Towards(at, plan->path(1)));
    ASSERT_TRUE(next.ok()) << next.status();
    at = *next;
  }
  ASSERT_LT(actions, 80);
  auto stopped = play->Step(id, v1::ACTION_STOP);
  ASSERT_TRUE(stopped.ok()) << stopped.status();
  EXPECT_TRUE(stopped->stopped());
  auto after = play->Step(id, v1::ACTION_LEFT);
  EXPECT_EQ(after.status().code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_TRUE(play->Finish().ok());
  auto score = eval.Score(id);
  ASSERT_TRUE(score.ok()) << score.status();
  EXPECT_TRUE(score->success());
  // Only navigators play.
  auto denied = guide.Play();
  auto st = denied->Step(id, v1::ACTION_LEFT).status();
  EXPECT_EQ(st.code(), absl::StatusCode::kPermissionDenied) << st;
  EXPECT_THAT(st.message(), HasSubstr("Play needs the navigator role"));
}

TEST_F(SimServerTest, AnExportedSessionResumesWhereItWas) {
  auto nav = As(kNav), guide = As(kGuide), eval = As(kEval);
  auto obs = nav.Start("0", "guide1");
  ASSERT_TRUE(obs.ok());
  const std::string id = obs->session_id();
  ASSERT_TRUE(nav.Act(id, v1::ACTION_RIGHT).ok());
  ASSERT_TRUE(nav.Act(id, v1::ACTION_UP).ok());
  auto before = nav.Observe(id);
  auto exported = nav.Export(id);
  ASSERT_TRUE(exported.ok()) << exported.status();
  EXPECT_GT(exported->expires_unix(), absl::ToUnixSeconds(absl::Now()));
  auto resumed = nav.Resume(exported->token());
  ASSERT_TRUE(resumed.ok()) << resumed.status();
  EXPECT_NE(resumed->session_id(), id);
  EXPECT_EQ(resumed->viewpoint(), before->viewpoint());
  EXPECT_EQ(resumed->heading(), before->heading());
  EXPECT_EQ(resumed->elevation(), before->elevation());
  EXPECT_EQ(resumed->steps(), before->steps());
  // The guide stays attached, and the resumed copy scores like the original after the same walk.
  ASSERT_TRUE(nav.Act(id, v1::ACTION_DOWN).ok());
  ASSERT_TRUE(nav.Act(resumed->session_id(), v1::ACTION_DOWN).ok());
  WalkToGoal(nav, guide, *nav.Observe(id));
  WalkToGoal(nav, guide, *nav.Observe(resumed->session_id()));
  auto a = eval.Score(id), b = eval.Score(resumed->session_id());
  ASSERT_TRUE(a.ok() && b.ok());
  EXPECT_EQ(a->SerializeAsString(), b->SerializeAsString());
  EXPECT_TRUE(a->oracle_success());
  // close=true moves it.
  auto moved = nav.Export(id, /*close=*/true);
  ASSERT_TRUE(moved.ok());
  EXPECT_EQ(nav.Observe(id).status().code(), absl::StatusCode::kNotFound);
  EXPECT_TRUE(nav.Resume(moved->token()).ok());
}

TEST_F(SimServerTest, TamperedForeignAndExpiredTokensAreRefused) {
  auto nav = As(kNav), nav2 = As(kNav2), guide = As(kGuide);
  auto obs = nav.Start("0", "guide1");
  ASSERT_TRUE(obs.ok());
  auto exported = nav.Export(obs->session_id());
  ASSERT_TRUE(exported.ok());
  const std::string token = exported->token();
  auto code = [](const absl::Status& st, absl::StatusCode want, const std::string& text) {
    EXPECT_EQ(st.code(), want) << st;
    EXPECT_THAT(st.message(), HasSubstr(text)) << st;
  };
  // Re-sign nothing, change the payload: move the session somewhere else.
  std::vector<std::string> parts = absl::StrSplit(token, '.');
  ASSERT_EQ(parts.size(), 3u);
  std::string bytes;
  ASSERT_TRUE(absl::WebSafeBase64Unescape(parts[1], &bytes));
  v1::SessionToken payload;
  ASSERT_TRUE(payload.ParseFromString(bytes));
  payload.set_owner("nav2");
  const std::string forged =
      absl::StrCat(parts[0], ".", absl::WebSafeBase64Escape(payload.SerializeAsString()), ".", parts[2]);
  code(nav2.Resume(forged).status(), absl::StatusCode::kInvalidArgument, "signature does not match");
  std::string flipped = token;
  flipped[flipped.size() / 2] = flipped[flipped.size() / 2] == 'A' ? 'B' : 'A';
  code(nav.Resume(flipped).status(), absl::StatusCode::kInvalidArgument, "token:");
  code(nav.Resume("garbage").status(), absl::StatusCode::kInvalidArgument, "not a navchat session token");
  code(nav.Resume("").status(), absl::StatusCode::kInvalidArgument, "token: empty");
  code(nav2.Resume(token).status(), absl::StatusCode::kPermissionDenied, "belongs to 'nav1'");
  code(guide.Resume(token).status(), absl::StatusCode::kPermissionDenied, "needs the navigator role");
  code(nav2.Export(obs->session_id()).status(), absl::StatusCode::kPermissionDenied, "another navigator");
  // Another key: another deployment.
  signer_ = server::TokenSigner::FromKey(std::string(32, 'z')).value();
  Restart({});
  code(As(kNav).Resume(token).status(), absl::StatusCode::kInvalidArgument, "signed by a server with another key");
  // Expired.
  server::Server::Options short_lived;
  short_lived.token_ttl = absl::Seconds(-1);
  Restart({}, short_lived);
  auto nav_again = AsPlain(kNav);  // its sessions' states would be expired at once too
  auto fresh = nav_again.Start("0");
  ASSERT_TRUE(fresh.ok());
  auto stale = nav_again.Export(fresh->session_id());
  ASSERT_TRUE(stale.ok());
  code(nav_again.Resume(stale->token()).status(), absl::StatusCode::kFailedPrecondition, "token: expired");
  EXPECT_EQ(server::TokenSigner::FromKey("short").status().code(), absl::StatusCode::kInvalidArgument);
}

TEST_F(SimServerTest, AdminLoadsEpisodesAsANewSplitAndOthersMayNot) {
  auto admin = As(kAdmin), nav = As(kNav), guide = As(kGuide);
  const std::string json = sim::SampleWorldFiles().episodes_json;
  auto n = admin.LoadEpisodes("extra", json, /*hidden=*/true);
  ASSERT_TRUE(n.ok()) << n.status();
  EXPECT_EQ(*n, 2);
  auto listed = nav.ListEpisodes("extra");
  ASSERT_TRUE(listed.ok()) << listed.status();
  ASSERT_EQ(listed->episodes_size(), 2);
  EXPECT_EQ(listed->episodes(0).episode_id(), "extra/0");
  auto obs = nav.Start("extra/0", "guide1");
  ASSERT_TRUE(obs.ok()) << obs.status();
  EXPECT_EQ(guide.PlannerView(obs->session_id()).status().code(), absl::StatusCode::kPermissionDenied);
  auto st = nav.LoadEpisodes("mine", json, false).status();
  EXPECT_EQ(st.code(), absl::StatusCode::kPermissionDenied) << st;
  EXPECT_THAT(st.message(), HasSubstr("LoadEpisodes needs the admin role"));
  st = admin.LoadEpisodes("extra", json, false).status();
  EXPECT_EQ(st.code(), absl::StatusCode::kAlreadyExists) << st;
  st = admin.LoadEpisodes("broken", "[{\"scan\": 3}]", false).status();
  EXPECT_EQ(st.code(), absl::StatusCode::kInvalidArgument) << st;
  EXPECT_THAT(st.message(), HasSubstr("LoadEpisodes(split 'broken')"));
  st = admin.LoadEpisodes("", json, false).status();
  EXPECT_EQ(st.code(), absl::StatusCode::kInvalidArgument) << st;
}

TEST_F(SimServerTest, DeadlinesAndMessageSizeAreLimits) {
  server::Server::Options small;
  small.listen.max_message_bytes = 64 << 10;
  Restart({}, small);
  auto nav = As(kNav);
  std::vector<std::string> ids(10000, std::string(20, 'x'));
  auto st = nav.Close(ids).status();
  EXPECT_EQ(st.code(), absl::StatusCode::kResourceExhausted) << st;
  EXPECT_FALSE(st.message().empty());
  sim_client::SimClient hurried(grpc::CreateChannel(address_, grpc::InsecureChannelCredentials()), kNav,
                             absl::Milliseconds(-1));  // already past when the call starts
  st = hurried.ListEpisodes("").status();
  EXPECT_EQ(st.code(), absl::StatusCode::kDeadlineExceeded) << st;
  EXPECT_FALSE(st.message().empty());
  EXPECT_TRUE(nav.ListScenes().ok());  // the server is unharmed
}

TEST_F(SimServerTest, MetricsCountRpcsByMethodAndCode) {
  server::Server::Options with_metrics;
  with_metrics.listen.metrics_address = "127.0.0.1:0";
  Restart({}, with_metrics);
  ASSERT_GT(server_->metrics_port(), 0);
  auto nav = As(kNav);
  auto obs = nav.Start("0");
  ASSERT_TRUE(obs.ok());
  for (int k = 0; k < 3; ++k) ASSERT_TRUE(nav.Act(obs->session_id(), v1::ACTION_LEFT).ok());
  EXPECT_FALSE(nav.Score(obs->session_id()).ok());
  httplib::Client http("127.0.0.1", server_->metrics_port());
  auto res = http.Get("/metrics");
  ASSERT_TRUE(res) << httplib::to_string(res.error());
  EXPECT_EQ(res->status, 200);
  const std::string& text = res->body;
  EXPECT_THAT(text, HasSubstr("navchat_rpcs_total{method=\"Act\",code=\"OK\"} 3\n"));
  EXPECT_THAT(text, HasSubstr("navchat_rpcs_total{method=\"Score\",code=\"PERMISSION_DENIED\"} 1\n"));
  EXPECT_THAT(text, HasSubstr("navchat_rpc_latency_seconds_bucket{method=\"Act\",le=\"+Inf\"} 3\n"));
  EXPECT_THAT(text, HasSubstr("navchat_rpc_latency_seconds_count{method=\"Act\"} 3\n"));
  EXPECT_THAT(text, HasSubstr("navchat_sessions 1\n"));
  EXPECT_THAT(text, HasSubstr("navchat_sessions_actions_total 3\n"));
  EXPECT_EQ(server_->metrics().Count(4, 0), 3u);  // Act, OK
  EXPECT_EQ(http.Get("/healthz")->body, "ok\n");
}

// A self-signed certificate for 127.0.0.1, made with the openssl tool.
class TlsTest : public SimServerTest {
 protected:
  static std::string MakeCert(const std::filesystem::path& dir, const std::string& name) {
    const std::string cmd = absl::StrCat(
        "openssl req -x509 -newkey rsa:2048 -nodes -days 1 -subj /CN=", name, " -addext subjectAltName=IP:127.0.0.1",
        " -keyout ", (dir / (name + ".key")).string(), " -out ", (dir / (name + ".pem")).string(), " 2>/dev/null");
    EXPECT_EQ(std::system(cmd.c_str()), 0) << cmd;
    return (dir / name).string();
  }
  void SetUp() override {
    dir_ = std::filesystem::temp_directory_path() / absl::StrCat("navchat-tls-", ::getpid());
    std::filesystem::create_directories(dir_);
    server_cert_ = MakeCert(dir_, "server");
    client_cert_ = MakeCert(dir_, "client");
  }
  void TearDown() override { std::filesystem::remove_all(dir_); }
  std::filesystem::path dir_;
  std::string server_cert_, client_cert_;
};

TEST_F(TlsTest, TlsServesOnlyTrustingClientsAndMutualTlsOnlyCertifiedOnes) {
  server::Server::Options tls;
  tls.listen.tls_cert_file = server_cert_ + ".pem";
  tls.listen.tls_key_file = server_cert_ + ".key";
  Restart({}, tls);
  auto channel = navchat::rpc::MakeChannel(address_, {.tls_ca_file = server_cert_ + ".pem"});
  ASSERT_TRUE(channel.ok()) << channel.status();
  sim_client::SimClient secure(*channel, kNav, absl::Seconds(10));
  auto scenes = secure.ListScenes();
  EXPECT_TRUE(scenes.ok()) << scenes.status();
  sim_client::SimClient plain(grpc::CreateChannel(address_, grpc::InsecureChannelCredentials()), kNav, absl::Seconds(3));
  EXPECT_EQ(plain.ListScenes().status().code(), absl::StatusCode::kUnavailable);

  tls.listen.tls_client_ca_file = client_cert_ + ".pem";
  Restart({}, tls);
  // Fail fast rather than wait for a server that will never accept this client.
  sim_client::SimClient no_cert(
      *navchat::rpc::MakeChannel(address_, {.tls_ca_file = server_cert_ + ".pem", .wait_for_ready = false}), kNav,
      absl::Seconds(3));
  EXPECT_EQ(no_cert.ListScenes().status().code(), absl::StatusCode::kUnavailable);
  auto certified = navchat::rpc::MakeChannel(address_, {.tls_ca_file = server_cert_ + ".pem",
                                                   .tls_cert_file = client_cert_ + ".pem",
                                                   .tls_key_file = client_cert_ + ".key"});
  ASSERT_TRUE(certified.ok());
  sim_client::SimClient with_cert(*certified, kNav, absl::Seconds(10));
  EXPECT_TRUE(with_cert.ListScenes().ok());

  // Bad files are named.
  server::Server::Options broken = tls;
  broken.listen.tls_key_file = (dir_ / "missing.key").string();
  auto world = sim::LoadWorldFromFiles(sim::SampleWorldFiles().world);
  auto core = std::make_unique<server::SimulatorCore>(*world, std::vector<server::SplitEpisodes>{}, server::CoreOptions{});
  auto failed = server::Server::BuildAndStart(broken, std::move(core), *server::Authenticator::FromSpecs({"admin:a:tokentoken"}),
                                              signer_);
  EXPECT_EQ(failed.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(failed.status().message(), HasSubstr("--tls-key"));
  EXPECT_THAT(failed.status().message(), HasSubstr("missing.key"));
  EXPECT_EQ(navchat::rpc::MakeChannel(address_, {.tls_ca_file = "/nonexistent.pem"}).status().code(),
            absl::StatusCode::kInvalidArgument);
}

// Every response (and refusal) any non-evaluator credential can obtain, on every RPC, is searched
// for the episode's end viewpoint ids and for its distances to the goal.
TEST_F(SimServerTest, NoNonEvaluatorResponseCarriesTheGoal) {
  auto world = sim::LoadWorldFromFiles(sim::SampleWorldFiles().world);
  auto eps = sim::ParseEpisodes(sim::SampleWorldFiles().episodes_json, "sample", **world);
  ASSERT_TRUE(eps.ok());
  const sim::Episode& ep = (*eps)[0];
  const sim::Scene& scene = *(*world)->Find(ep.view.scan);
  // The planner view is the guide's by design: the path towards the goal and the views along it,
  // navigable neighbours included. This start is 6 hops from the goal; a 4-hop view (whose last
  // views list neighbours 5 hops away) must not carry it.
  ASSERT_GT(sim::PlannerPath(scene, ep.view.start_viewpoint, ep.goal.end_viewpoints, 100).size(), 6u);
  std::vector<std::string> secrets;
  for (int v : ep.goal.end_viewpoints) secrets.push_back(scene.viewpoint(v).id);
  // Goal distances, as double and float bytes and as text; those no longer than an edge could be an
  // edge's length, which is public, so they are left out.
  double longest_edge = 0;
  for (int v = 0; v < scene.num_viewpoints(); ++v) {
    for (double d : scene.NeighborDistances(v)) longest_edge = std::max(longest_edge, d);
  }
  for (int v = 0; v < scene.num_viewpoints(); ++v) {
    if (!scene.viewpoint(v).included) continue;
    const double d = sim::DistanceToNearest(scene, v, ep.goal.end_viewpoints);
    if (d <= longest_edge || !std::isfinite(d)) continue;
    const float f = static_cast<float>(d);
    secrets.emplace_back(reinterpret_cast<const char*>(&d), sizeof d);
    secrets.emplace_back(reinterpret_cast<const char*>(&f), sizeof f);
    if (const std::string text = absl::StrCat(d); text.size() >= 5) secrets.push_back(text);  // not "10"
  }
  std::vector<std::string> seen;
  auto keep = [&](const auto& result) {
    if constexpr (std::is_same_v<std::decay_t<decltype(*result)>, int>) {
      seen.push_back(result.ok() ? absl::StrCat(*result) : result.status().ToString());
    } else if (result.ok()) {
      seen.push_back(result->SerializeAsString());
    } else {
      seen.push_back(result.status().ToString());
    }
  };
  auto keep_status = [&](const absl::Status& st) { seen.push_back(st.ToString()); };
  auto nav = As(kNav), guide = As(kGuide), other_guide = As(kTrustedGuide), nav2 = As(kNav2), admin_less = As(kNav2);
  for (auto* who : {&nav, &guide, &nav2}) {
    keep(who->ListScenes());
    keep(who->ListEpisodes(""));
  }
  auto obs = nav.Start("0", "guide1");
  ASSERT_TRUE(obs.ok());
  keep(obs);
  const std::string id = obs->session_id();
  for (v1::Action a : {v1::ACTION_LEFT, v1::ACTION_UP, v1::ACTION_DOWN, v1::ACTION_RIGHT}) keep(nav.Act(id, a));
  v1::ActBatchRequest batch;
  v1::ActRequest* item = batch.add_acts();
  item->set_session_id(id);
  item->set_action(v1::ACTION_LEFT);
  batch.add_acts()->set_session_id("nope");
  keep(nav.ActBatch(batch));
  keep(nav.Observe(id));
  keep(guide.Observe(id));
  auto forks = nav.Fork(id, 2);
  ASSERT_TRUE(forks.ok());
  for (const auto& f : *forks) seen.push_back(f.SerializeAsString());
  keep(nav.Close({(*forks)[0].session_id()}));
  auto play = nav.Play();
  keep(play->Step(id, v1::ACTION_UNSPECIFIED));
  keep(play->Step(id, v1::ACTION_RIGHT));
  keep_status(play->Finish());
  auto exported = nav.Export(id);
  ASSERT_TRUE(exported.ok());
  keep(exported);
  std::vector<std::string> parts = absl::StrSplit(exported->token(), '.');
  std::string payload;
  ASSERT_TRUE(absl::WebSafeBase64Unescape(parts[1], &payload));
  seen.push_back(payload);
  keep(nav.Resume(exported->token()));
  auto plan = guide.PlannerView(id, 4);
  ASSERT_TRUE(plan.ok()) << plan.status();
  EXPECT_EQ(plan->path_size(), 5);
  keep(plan);
  // Refusals: what each non-evaluator is told when it reaches for more.
  for (auto* who : {&nav, &guide, &other_guide, &nav2}) {
    if (who != &guide) keep(who->PlannerView(id));  // the attached guide's 4-hop view is above
    keep(who->Score(id));
    keep(who->Observe(id));
    keep_status(who->LoadEpisodes("x", sim::SampleWorldFiles().episodes_json, false).status());
  }
  keep(admin_less.Export(id));
  keep(guide.Act(id, v1::ACTION_STOP));
  keep(nav.Act(id, v1::ACTION_STOP));
  keep(nav.Act(id, v1::ACTION_LEFT));  // after stop
  keep(nav.Observe(id));
  ASSERT_GT(seen.size(), 40u);
  for (const std::string& r : seen) {
    for (const std::string& secret : secrets) {
      ASSERT_EQ(r.find(secret), std::string::npos) << "response " << (&r - seen.data()) << ": a goal secret (" << absl::CEscape(secret) << ") leaked in "
                                                  << absl::CEscape(r.substr(0, 200));
    }
  }
}

// Any replica sharing the token key serves a session from the state its client sends (here: the server
// restarted, holding nothing); a call sent again with the same state gives the same result (applied
// once to that state); client-held sessions make room at the server's limit and come back from their
// states; the score ledger keeps a run's once-an-episode score and its run limit across restarts.
TEST_F(SimServerTest, AnyReplicaSharingTheKeyServesASessionFromItsState) {
  auto nav = As(kNav);
  auto obs = nav.Start("0", "guide1");
  ASSERT_TRUE(obs.ok()) << obs.status();
  ASSERT_FALSE(obs->state().empty());
  const std::string id = obs->session_id();
  auto one = nav.Act(id, v1::ACTION_LEFT);
  ASSERT_TRUE(one.ok());
  const std::string before = nav.StateOf(id);
  auto two = nav.Act(id, v1::ACTION_UP);
  ASSERT_TRUE(two.ok());
  Restart({});  // another replica: no session here
  auto there = As(kNav);
  EXPECT_EQ(AsPlain(kNav).Observe(id).status().code(), absl::StatusCode::kNotFound);
  there.Remember(id, two->state());
  auto three = there.Act(id, v1::ACTION_RIGHT);
  ASSERT_TRUE(three.ok()) << three.status();
  EXPECT_EQ(three->session_id(), id);
  EXPECT_EQ(three->steps(), 3);
  EXPECT_GE(server_->core().counters().adopted.load(), 1u);
  // The same call again with the same state (a retry after a lost response): the same result.
  there.Remember(id, before);
  auto again = there.Act(id, v1::ACTION_UP);
  ASSERT_TRUE(again.ok()) << again.status();
  EXPECT_EQ(again->viewpoint(), two->viewpoint());
  EXPECT_EQ(again->view_index(), two->view_index());
  EXPECT_EQ(again->steps(), two->steps());
  // The guide reads the planner view on this replica from the state too.
  auto guide = As(kGuide);
  guide.Remember(id, again->state());
  EXPECT_TRUE(guide.PlannerView(id).ok());

  // Client-held sessions make room at the limit, for their own credential only; the plain client's never go.
  server::CoreOptions small;
  small.max_sessions = 3;
  Restart(small);
  auto plain = AsPlain(kNav2);
  std::vector<std::string> plain_ids;
  for (int k = 0; k < 2; ++k) {
    auto s = plain.Start("0");
    ASSERT_TRUE(s.ok()) << k << ": " << s.status();
    plain_ids.push_back(s->session_id());
  }
  auto held = As(kNav);
  std::vector<v1::Observation> starts;
  for (int k = 0; k < 5; ++k) {
    auto s = held.Start("0");
    ASSERT_TRUE(s.ok()) << k << ": " << s.status();
    starts.push_back(*s);
  }
  EXPECT_LE(server_->core().num_sessions(), 3);
  EXPECT_GE(server_->core().counters().evicted.load(), 4u);
  for (const v1::Observation& s : starts) EXPECT_TRUE(held.Observe(s.session_id()).ok()) << "back from its state";
  for (const std::string& id : plain_ids) EXPECT_TRUE(plain.Observe(id).ok()) << "another credential's never evicts it";
  auto full = plain.Start("0").status();
  EXPECT_EQ(full.code(), absl::StatusCode::kResourceExhausted) << full;
  EXPECT_THAT(full.message(), HasSubstr("limit of 3 sessions"));

  // The score ledger: once a run across restarts (replicas), and the run limit too.
  server::CoreOptions ledger;
  ledger.score_ledger = ::testing::TempDir() + "/ledger";
  std::filesystem::remove_all(ledger.score_ledger);
  std::filesystem::create_directories(ledger.score_ledger);
  ledger.max_runs_per_principal = 1;
  Restart(ledger);
  auto run = As(kEval).CreateRun("test");
  ASSERT_TRUE(run.ok()) << run.status();
  auto nav3 = As(kNav), trusted = As(kTrustedGuide);
  auto root = nav3.Start("test/0", "house-guide", run->run_id());
  ASSERT_TRUE(root.ok()) << root.status();
  WalkToGoal(nav3, trusted, *root);
  auto stopped = nav3.Act(root->session_id(), v1::ACTION_STOP);
  ASSERT_TRUE(stopped.ok());
  auto eval = As(kEval);
  eval.Remember(root->session_id(), stopped->state());
  EXPECT_TRUE(eval.Score(root->session_id()).ok());
  Restart(ledger);  // another replica with the same ledger, or this one restarted
  auto eval2 = As(kEval);
  eval2.Remember(root->session_id(), stopped->state());
  auto twice = eval2.Score(root->session_id()).status();
  EXPECT_EQ(twice.code(), absl::StatusCode::kAlreadyExists) << twice;
  auto more = As(kEval).CreateRun("test").status();
  EXPECT_EQ(more.code(), absl::StatusCode::kResourceExhausted) << more;
}

}  // namespace
}  // namespace navchat
