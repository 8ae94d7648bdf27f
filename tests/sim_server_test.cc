// End-to-end tests of navchat-sim's service through a real gRPC server on loopback.
#include <cstdio>
#include <fstream>

#include <algorithm>

#include "tests/sim_server_fixture.h"

namespace navchat {
namespace {

using ::testing::HasSubstr;

TEST_F(SimServerTest, AFullEpisodeGuidedByThePlannerReachesTheGoal) {
  auto nav = As(kNav);
  auto guide = As(kGuide);
  auto eval = As(kEval);
  auto scenes = nav.ListScenes();
  ASSERT_TRUE(scenes.ok()) << scenes.status();
  EXPECT_EQ(scenes->scenes_size(), 2);
  auto obs = nav.Start("0", "guide1");
  ASSERT_TRUE(obs.ok()) << obs.status();
  const std::string id = obs->session_id();
  int actions = 0;
  while (actions < 80) {
    auto plan = guide.PlannerView(id);
    ASSERT_TRUE(plan.ok()) << plan.status();
    if (plan->path_size() == 1) break;  // in the goal room
    auto next = nav.Act(id, Towards(*obs, plan->path(1)));
    ASSERT_TRUE(next.ok()) << next.status();
    obs = next;
    ++actions;
  }
  ASSERT_LT(actions, 80) << "stuck at " << obs->viewpoint();
  ASSERT_TRUE(nav.Act(id, v1::ACTION_STOP).ok());
  auto score = eval.Score(id);
  ASSERT_TRUE(score.ok()) << score.status();
  EXPECT_TRUE(score->success());
  EXPECT_NEAR(score->goal_progress(), score->ceiling(), 1e-9);
  EXPECT_GT(score->ceiling(), 4.0);
  // After stop the session is terminal.
  auto after = nav.Act(id, v1::ACTION_LEFT);
  EXPECT_EQ(after.status().code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_THAT(after.status().message(), HasSubstr("already stopped"));
}

TEST_F(SimServerTest, ForkedSessionsDiverge) {
  auto nav = As(kNav);
  auto obs = nav.Start("0");
  ASSERT_TRUE(obs.ok());
  auto copies = nav.Fork(obs->session_id(), 3);
  ASSERT_TRUE(copies.ok()) << copies.status();
  ASSERT_EQ(copies->size(), 3u);
  for (const auto& c : *copies) {
    EXPECT_EQ(c.viewpoint(), obs->viewpoint());
    EXPECT_NE(c.session_id(), obs->session_id());
  }
  ASSERT_TRUE(nav.Act((*copies)[0].session_id(), v1::ACTION_RIGHT).ok());
  absl::StatusOr<v1::Observation> moved = (*copies)[1];
  while (moved.ok() && moved->navigable_size() == 0) moved = nav.Act((*copies)[1].session_id(), v1::ACTION_RIGHT);
  ASSERT_TRUE(moved.ok()) << moved.status();
  moved = nav.Act((*copies)[1].session_id(), v1::ACTION_FORWARD);
  ASSERT_TRUE(moved.ok()) << moved.status();
  auto original = nav.Observe(obs->session_id());
  auto a = nav.Observe((*copies)[0].session_id());
  ASSERT_TRUE(original.ok() && a.ok());
  EXPECT_EQ(original->heading(), obs->heading());
  EXPECT_NE(a->heading(), original->heading());
  EXPECT_NE(moved->viewpoint(), original->viewpoint());
  EXPECT_EQ(server_->core().num_sessions(), 4);
}

TEST_F(SimServerTest, OneCallActsOnAHundredSessions) {
  auto nav = As(kNav);
  auto obs = nav.Start("1");
  ASSERT_TRUE(obs.ok());
  auto copies = nav.Fork(obs->session_id(), 64);
  auto more = nav.Fork(obs->session_id(), 35);
  ASSERT_TRUE(copies.ok() && more.ok());
  copies->insert(copies->end(), more->begin(), more->end());
  copies->push_back(*obs);
  ASSERT_EQ(copies->size(), 100u);
  v1::ActBatchRequest batch;
  for (size_t k = 0; k < copies->size(); ++k) {
    v1::ActRequest* act = batch.add_acts();
    act->set_session_id((*copies)[k].session_id());
    act->set_action(k % 2 ? v1::ACTION_RIGHT : v1::ACTION_LEFT);
  }
  v1::ActRequest* missing = batch.add_acts();
  missing->set_session_id("no-such-session");
  missing->set_action(v1::ACTION_LEFT);
  auto result = nav.ActBatch(batch);
  ASSERT_TRUE(result.ok()) << result.status();
  ASSERT_EQ(result->results_size(), 101);
  for (int k = 0; k < 100; ++k) {
    EXPECT_EQ(result->results(k).code(), 0) << result->results(k).error();
    EXPECT_EQ(result->results(k).observation().steps(), 1);
  }
  EXPECT_EQ(result->results(100).code(), static_cast<int>(absl::StatusCode::kNotFound));
  EXPECT_THAT(result->results(100).error(), HasSubstr("'no-such-session' not found"));
}

TEST_F(SimServerTest, EveryRoleViolationIsDenied) {
  auto nav = As(kNav), nav2 = As(kNav2), guide = As(kGuide), eval = As(kEval);
  auto obs = nav.Start("0", "guide1");
  ASSERT_TRUE(obs.ok());
  const std::string id = obs->session_id();
  auto denied = [](const absl::Status& st, const std::string& what) {
    EXPECT_EQ(st.code(), absl::StatusCode::kPermissionDenied) << what << ": " << st;
    EXPECT_FALSE(st.message().empty()) << what;
  };
  denied(nav.PlannerView(id).status(), "navigator PlannerView");
  denied(nav.Score(id).status(), "navigator Score");
  denied(guide.Act(id, v1::ACTION_LEFT).status(), "guide Act");
  denied(guide.Start("0").status(), "guide Start");
  denied(guide.Score(id).status(), "guide Score");
  denied(eval.Act(id, v1::ACTION_LEFT).status(), "evaluator Act");
  denied(eval.PlannerView(id).status(), "evaluator PlannerView");
  denied(nav2.Act(id, v1::ACTION_LEFT).status(), "another navigator's Act");
  denied(nav2.Observe(id).status(), "another navigator's Observe");
  denied(nav2.Fork(id, 1).status(), "another navigator's Fork");
  denied(nav2.Close({id}).status(), "another navigator's Close");
  auto unattached = nav.Start("0", "someone-else");
  ASSERT_TRUE(unattached.ok());
  auto st = guide.PlannerView(unattached->session_id()).status();
  denied(st, "unattached guide");
  EXPECT_THAT(st.message(), HasSubstr("guide 'guide1' is not attached"));
  // Hidden split: the attached guide is refused unless trusted.
  auto listed = nav.ListEpisodes("test");
  ASSERT_TRUE(listed.ok()) << listed.status();
  ASSERT_EQ(listed->episodes_size(), 2);
  EXPECT_EQ(listed->episodes(0).episode_id(), "test/0");  // the id repeats split "sample"'s
  auto hidden = nav.Start(listed->episodes(0).episode_id(), "guide1");
  ASSERT_TRUE(hidden.ok()) << hidden.status();
  st = guide.PlannerView(hidden->session_id()).status();
  denied(st, "untrusted guide on a hidden split");
  EXPECT_THAT(st.message(), HasSubstr("hidden split 'test'"));
  auto trusted_session = nav.Start("test/0", "house-guide");
  ASSERT_TRUE(trusted_session.ok());
  EXPECT_TRUE(As(kTrustedGuide).PlannerView(trusted_session->session_id()).ok());
  // No credential, or a wrong one.
  auto anon = As("not-a-real-token");
  EXPECT_EQ(anon.ListScenes().status().code(), absl::StatusCode::kUnauthenticated);
}

// The hidden split's scoring oracle is gone: every way around the run rules is refused.
TEST_F(SimServerTest, AHiddenSplitIsScoredOnlyOnceAnEpisodeFromAnEndedRootSessionOfTheCallersRun) {
  server::CoreOptions o;
  o.max_runs_per_principal = 2;
  o.audit_log = ::testing::TempDir() + "/audit.jsonl";
  std::remove(o.audit_log.c_str());
  Restart(o);
  auto nav = As(kNav), guide = As(kTrustedGuide), eval = As(kEval), admin = As(kAdmin);
  auto refused = [](const absl::Status& st, absl::StatusCode code, const std::string& text) {
    EXPECT_EQ(st.code(), code) << st;
    EXPECT_THAT(st.message(), HasSubstr(text)) << st;
  };
  refused(nav.CreateRun("test").status(), absl::StatusCode::kPermissionDenied, "CreateRun needs the evaluator role");
  refused(eval.CreateRun("nope").status(), absl::StatusCode::kNotFound, "split 'nope' is not loaded");
  auto run = eval.CreateRun("test");
  ASSERT_TRUE(run.ok()) << run.status();
  EXPECT_TRUE(run->hidden());
  EXPECT_EQ(run->max_actions(), 80);
  // No run: no score on the hidden split (the oracle the old Score was).
  auto bare = nav.Start("test/0", "house-guide");
  ASSERT_TRUE(bare.ok());
  refused(eval.Score(bare->session_id()).status(), absl::StatusCode::kPermissionDenied, "only within an evaluation run");
  refused(admin.Score(bare->session_id()).status(), absl::StatusCode::kPermissionDenied, "only within an evaluation run");
  // A session of the run must be of its split.
  refused(nav.Start("0", "house-guide", run->run_id()).status(), absl::StatusCode::kInvalidArgument, "is of split 'test'");
  refused(nav.Start("test/0", "house-guide", "run-bogus").status(), absl::StatusCode::kNotFound,
          "is not an evaluation run's id");
  auto root = nav.Start("test/0", "house-guide", run->run_id());
  ASSERT_TRUE(root.ok()) << root.status();
  // A live session: not yet.
  refused(eval.Score(root->session_id()).status(), absl::StatusCode::kFailedPrecondition, "not ended");
  auto forks = nav.Fork(root->session_id(), 1);
  ASSERT_TRUE(forks.ok());
  const std::string fork = (*forks)[0].session_id();
  WalkToGoal(nav, guide, *root);
  ASSERT_TRUE(nav.Act(root->session_id(), v1::ACTION_STOP).ok());
  ASSERT_TRUE(nav.Act(fork, v1::ACTION_STOP).ok());
  // A fork never, even ended.
  refused(eval.Score(fork).status(), absl::StatusCode::kPermissionDenied, "a fork is never scored");
  // Another credential's run: not this one's.
  refused(admin.Score(root->session_id()).status(), absl::StatusCode::kPermissionDenied, "another evaluator");
  auto score = eval.Score(root->session_id());
  ASSERT_TRUE(score.ok()) << score.status();
  EXPECT_TRUE(score->success());
  // Twice: no.
  refused(eval.Score(root->session_id()).status(), absl::StatusCode::kAlreadyExists, "already scored");
  // Another root session of the same episode in the same run: no; in another run: once more.
  auto again = nav.Start("test/0", "house-guide", run->run_id());
  ASSERT_TRUE(nav.Act(again->session_id(), v1::ACTION_STOP).ok());
  refused(eval.Score(again->session_id()).status(), absl::StatusCode::kAlreadyExists, "already scored");
  auto run2 = eval.CreateRun("test");
  ASSERT_TRUE(run2.ok());
  auto other = nav.Start("test/0", "house-guide", run2->run_id());
  ASSERT_TRUE(nav.Act(other->session_id(), v1::ACTION_STOP).ok());
  EXPECT_TRUE(eval.Score(other->session_id()).ok());
  // A session exported and resumed keeps its run and stays a fork if it was one.
  auto token = nav.Export(fork, true);
  ASSERT_TRUE(token.ok()) << token.status();
  auto resumed = nav.Resume(token->token());
  ASSERT_TRUE(resumed.ok()) << resumed.status();
  refused(eval.Score(resumed->session_id()).status(), absl::StatusCode::kPermissionDenied, "a fork is never scored");
  // A run's session does not move to a server without its run (it could act past the limit there).
  auto moving = nav.Start("test/1", "house-guide", run->run_id());
  auto moved = nav.Export(moving->session_id(), false);
  ASSERT_TRUE(moved.ok());
  // Past the run limit.
  refused(eval.CreateRun("test").status(), absl::StatusCode::kResourceExhausted, "limit of 2 evaluation runs");
  // The action limit of a run ends its sessions: scored without a stop, no action past it.
  auto short_run = As(kAdmin).CreateRun("test", 3);
  ASSERT_TRUE(short_run.ok()) << short_run.status();
  auto capped = nav.Start("test/1", "house-guide", short_run->run_id());
  for (int i = 0; i < 3; ++i) ASSERT_TRUE(nav.Act(capped->session_id(), v1::ACTION_LEFT).ok());
  refused(nav.Act(capped->session_id(), v1::ACTION_LEFT).status(), absl::StatusCode::kFailedPrecondition, "limit of 3 actions");
  EXPECT_TRUE(admin.Score(capped->session_id()).ok());
  // A non-hidden split scores as before (training's progress rule): any session, any time.
  auto open = nav.Start("0", "house-guide");
  auto open_fork = nav.Fork(open->session_id(), 1);
  EXPECT_TRUE(eval.Score(open->session_id()).ok());
  EXPECT_TRUE(eval.Score(open->session_id()).ok());
  EXPECT_TRUE(eval.Score((*open_fork)[0].session_id()).ok());
  // The audit log: three runs and three scores, who and which episode.
  std::ifstream audit(o.audit_log);
  std::string line, all;
  int runs = 0, scores = 0;
  while (std::getline(audit, line)) {
    runs += line.find("\"event\":\"run\"") != std::string::npos;
    scores += line.find("\"event\":\"score\"") != std::string::npos;
    all += line;
  }
  EXPECT_EQ(runs, 3);
  EXPECT_EQ(scores, 3);
  EXPECT_THAT(all, HasSubstr("\"evaluator\":\"eval\""));
  EXPECT_THAT(all, HasSubstr("\"episode\":\"test/0\""));
  // A run's id is signed: a replica sharing the key (here: the server restarted) knows the run and
  // resumes its session; the episodes it scored are in the score ledger the replicas share.
  server::CoreOptions fresh;
  Restart(fresh);
  EXPECT_TRUE(As(kNav).Resume(moved->token()).ok());
  // An audit log that cannot be written refuses the run rather than leave it unaudited.
  fresh.audit_log = "/nonexistent-dir/audit.jsonl";
  Restart(fresh);
  refused(As(kEval).CreateRun("test").status(), absl::StatusCode::kUnavailable, "cannot open");
}

// The teacher's credential: the planner view of any session of a non-hidden split, of none on a hidden one,
// and nothing else a guide or navigator may do.
TEST_F(SimServerTest, AnOracleCredentialReadsPlannerViewsOfOpenSplitsOnly) {
  auto nav = As(kNav), oracle = As(kOracle);
  auto open = nav.Start("0", "guide1");  // attached to another guide
  ASSERT_TRUE(open.ok());
  EXPECT_TRUE(oracle.PlannerView(open->session_id()).ok());
  auto hidden = nav.Start("test/0", "oracle1");  // even when the session names it
  ASSERT_TRUE(hidden.ok());
  auto st = oracle.PlannerView(hidden->session_id()).status();
  EXPECT_EQ(st.code(), absl::StatusCode::kPermissionDenied);
  EXPECT_THAT(st.message(), HasSubstr("an oracle credential never reads its planner view"));
  EXPECT_EQ(oracle.Act(open->session_id(), v1::ACTION_LEFT).status().code(), absl::StatusCode::kPermissionDenied);
  EXPECT_EQ(oracle.Score(open->session_id()).status().code(), absl::StatusCode::kPermissionDenied);
  // Not for other roles, and not trusted at once.
  EXPECT_FALSE(server::Authenticator::FromSpecs({"navigator+oracle:n:a-long-token"}).ok());
  EXPECT_FALSE(server::Authenticator::FromJson(
                   R"({"credentials": [{"name": "g", "role": "guide", "token": "a-long-token", "trusted": true, "oracle": true}]})",
                   "creds.json")
                   .ok());
}

TEST_F(SimServerTest, BadRequestsGetTheirCodeAndAClearMessage) {
  auto nav = As(kNav);
  auto code = [](const absl::Status& st, absl::StatusCode want, const std::string& text) {
    EXPECT_EQ(st.code(), want) << st;
    EXPECT_THAT(st.message(), HasSubstr(text));
  };
  code(nav.Observe("deadbeef").status(), absl::StatusCode::kNotFound, "session 'deadbeef' not found");
  code(nav.Start("999").status(), absl::StatusCode::kNotFound, "episode '999' not found");
  code(nav.Start("").status(), absl::StatusCode::kInvalidArgument, "episode_id: empty");
  auto obs = nav.Start("0");
  ASSERT_TRUE(obs.ok());
  code(nav.Act(obs->session_id(), static_cast<v1::Action>(42)).status(), absl::StatusCode::kInvalidArgument,
       "action: 42 is not an action");
  code(nav.Act(obs->session_id(), v1::ACTION_UNSPECIFIED).status(), absl::StatusCode::kInvalidArgument, "action: 0");
  code(nav.Fork(obs->session_id(), 0).status(), absl::StatusCode::kInvalidArgument, "count: 0, expected 1..64");
  code(nav.Fork(obs->session_id(), 65).status(), absl::StatusCode::kInvalidArgument, "count: 65");
  ASSERT_TRUE(nav.Close({obs->session_id()}).ok());
  code(nav.Fork(obs->session_id(), 1).status(), absl::StatusCode::kNotFound, "not found");
  code(nav.Act(obs->session_id(), v1::ACTION_LEFT).status(), absl::StatusCode::kNotFound, "not found");
  v1::ActBatchRequest big;
  for (int k = 0; k < 4097; ++k) big.add_acts()->set_session_id("x");
  code(nav.ActBatch(big).status(), absl::StatusCode::kResourceExhausted, "4097 items, at most 4096");
  code(nav.ListEpisodes("nope").status(), absl::StatusCode::kNotFound, "split 'nope' is not loaded");
}

TEST_F(SimServerTest, SessionLimitsAndIdleExpiry) {
  server::CoreOptions options;
  options.max_sessions_per_principal = 3;
  options.max_sessions = 4;
  options.idle_timeout = absl::Seconds(60);
  Restart(options);
  auto nav = AsPlain(kNav), nav2 = AsPlain(kNav2);  // clients that keep no states: held here, counted
  auto obs = nav.Start("0");
  ASSERT_TRUE(obs.ok());
  ASSERT_TRUE(nav.Fork(obs->session_id(), 2).ok());
  auto st = nav.Start("0").status();
  EXPECT_EQ(st.code(), absl::StatusCode::kResourceExhausted);
  EXPECT_THAT(st.message(), HasSubstr("'nav1' holds its limit of 3 sessions"));
  ASSERT_TRUE(nav2.Start("0").ok());
  st = nav2.Start("0").status();
  EXPECT_EQ(st.code(), absl::StatusCode::kResourceExhausted);
  EXPECT_THAT(st.message(), HasSubstr("limit of 4 sessions"));
  now_ += absl::Seconds(61);
  st = nav.Observe(obs->session_id()).status();
  EXPECT_EQ(st.code(), absl::StatusCode::kNotFound);
  EXPECT_THAT(st.message(), HasSubstr("expired after 1m idle"));
  // The other idle sessions are swept when a new one needs room.
  EXPECT_TRUE(nav2.Start("0").ok());
  EXPECT_EQ(server_->core().num_sessions(), 4);
  EXPECT_TRUE(nav2.Start("0").ok());
  EXPECT_EQ(server_->core().num_sessions(), 2);
}

TEST_F(SimServerTest, NoNavigatorResponseCarriesGoalViewpoints) {
  auto nav = As(kNav);
  std::vector<std::string> responses;
  auto eps = nav.ListEpisodes("");
  ASSERT_TRUE(eps.ok());
  responses.push_back(eps->SerializeAsString());
  auto scenes = nav.ListScenes();
  responses.push_back(scenes->SerializeAsString());
  auto obs = nav.Start("0");
  ASSERT_TRUE(obs.ok());
  responses.push_back(obs->SerializeAsString());
  // A few turns at the start, far from the goal room (its viewpoints are not neighbours there).
  for (v1::Action a : {v1::ACTION_LEFT, v1::ACTION_UP, v1::ACTION_DOWN, v1::ACTION_RIGHT}) {
    auto o = nav.Act(obs->session_id(), a);
    ASSERT_TRUE(o.ok());
    responses.push_back(o->SerializeAsString());
  }
  responses.push_back(nav.Observe(obs->session_id())->SerializeAsString());
  auto forks = nav.Fork(obs->session_id(), 2);
  for (const auto& f : *forks) responses.push_back(f.SerializeAsString());
  responses.push_back(nav.PlannerView(obs->session_id()).status().ToString());
  responses.push_back(nav.Score(obs->session_id()).status().ToString());
  ASSERT_FALSE(goal_ids_.empty());
  for (const std::string& r : responses) {
    for (const std::string& goal : goal_ids_) EXPECT_EQ(r.find(goal), std::string::npos) << "goal " << goal << " leaked";
  }
}

}  // namespace
}  // namespace navchat
