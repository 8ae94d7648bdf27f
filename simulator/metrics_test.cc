#include "simulator/metrics.h"

#include <filesystem>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "simulator/planner.h"
#include "simulator/test_graphs.h"

namespace navchat::sim {
namespace {

using ::testing::ElementsAre;
using ::testing::HasSubstr;

// A line a - b - c - d - e, 2 m apart, plus f hanging off e. Goal room {d, e}.
class MetricsTest : public ::testing::Test {
 protected:
  void SetUp() override {
    WorldFiles files;
    files.connectivity.emplace_back(
        "line", testing::ConnectivityJson(
                    {{"a", 0, 0, 0}, {"b", 2, 0, 0}, {"c", 4, 0, 0}, {"d", 6, 0, 0}, {"e", 8, 0, 0}, {"f", 8, 2, 0}},
                    {{0, 1}, {1, 2}, {2, 3}, {3, 4}, {4, 5}}));
    auto world = LoadWorldFromFiles(files);
    ASSERT_TRUE(world.ok()) << world.status();
    world_ = *world;
    scene_ = world_->Find("line");
    ep_.view.id = "1";
    ep_.view.scan = "line";
    ep_.view.start_viewpoint = 0;
    ep_.goal.end_viewpoints = {4, 3};
    ep_.goal.planner_path = {0, 1, 2, 3};
    ep_.goal.player_path = {0, 1, 2, 3, 4, 5};
  }
  std::shared_ptr<const World> world_;
  const Scene* scene_ = nullptr;
  Episode ep_;
};

TEST_F(MetricsTest, GoalProgressSuccessAndSpl) {
  // a a b c c -> ends at c: 2 m from d.
  std::vector<int> traj = {0, 0, 1, 2, 2};
  auto s = ScoreTrajectory(*scene_, ep_, traj, GoalKind::kEndViewpoints);
  ASSERT_TRUE(s.ok()) << s.status();
  EXPECT_DOUBLE_EQ(s->ceiling, 6.0);
  EXPECT_DOUBLE_EQ(s->goal_progress, 4.0);
  EXPECT_DOUBLE_EQ(s->nav_error, 2.0);
  EXPECT_TRUE(s->success);
  EXPECT_DOUBLE_EQ(s->path_length, 4.0);
  EXPECT_DOUBLE_EQ(s->spl, 6.0 / 6.0 * 1.0);  // shortest 6 > walked 4: shortest / max(4, 6)
  EXPECT_THAT(s->gp_curve, ElementsAre(4.0, 4.0));
  // Against the human's end f (2 m beyond e): 6 m from c, failure.
  s = ScoreTrajectory(*scene_, ep_, traj, GoalKind::kPlayerPathEnd);
  ASSERT_TRUE(s.ok());
  EXPECT_DOUBLE_EQ(s->nav_error, 6.0);
  EXPECT_FALSE(s->success);
  EXPECT_DOUBLE_EQ(s->spl, 0.0);
}

TEST_F(MetricsTest, OracleStoppingUsesTheBestPoint) {
  std::vector<int> traj = {0, 1, 2, 3, 4, 3, 2, 1};  // reaches e, walks back to b
  auto s = ScoreTrajectory(*scene_, ep_, traj, GoalKind::kEndViewpoints);
  ASSERT_TRUE(s.ok());
  EXPECT_DOUBLE_EQ(s->goal_progress, 2.0);
  EXPECT_DOUBLE_EQ(s->oracle_goal_progress, 6.0);
  EXPECT_FALSE(s->success);
  EXPECT_TRUE(s->oracle_success);
  EXPECT_DOUBLE_EQ(s->path_length, 14.0);
  EXPECT_THAT(s->gp_curve, ElementsAre(6.0, 2.0));  // point 4 (at e), then the final
}

TEST_F(MetricsTest, InvalidTrajectoriesAreReportedStepByStep) {
  std::vector<int> traj = {0, 2, 3, 5};
  auto s = ScoreTrajectory(*scene_, ep_, traj, GoalKind::kEndViewpoints);
  EXPECT_EQ(s.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(s.status().message(), HasSubstr("2 move(s) between non-adjacent viewpoints: step 1 'a' -> 'c'; step 3 'd' -> 'f'"));
  traj = {1, 2};
  s = ScoreTrajectory(*scene_, ep_, traj, GoalKind::kEndViewpoints);
  EXPECT_THAT(s.status().message(), HasSubstr("trajectory[0] is 'b', the episode starts at 'a'"));
}

TEST_F(MetricsTest, ScoreResultsListsEveryProblemAndScoresTheRest) {
  Episode ep2 = ep_;
  ep2.view.id = "2";
  Episode ep3 = ep_;
  ep3.view.id = "3";
  std::vector<Episode> eps = {ep_, ep2, ep3};
  std::vector<ResultEntry> results = {
      {"1", {{"a", 0, 0}, {"b", 0, 0}}},
      {"2", {{"a", 0, 0}, {"zz", 0, 0}}},
      {"1", {{"a", 0, 0}}},
      {"9", {{"a", 0, 0}}},
  };
  ScoreReport report = ScoreResults(*world_, eps, results, GoalKind::kEndViewpoints);
  ASSERT_EQ(report.items.size(), 1u);
  EXPECT_EQ(report.summary.scored, 1);
  EXPECT_EQ(report.summary.invalid, 3);
  EXPECT_EQ(report.summary.missing, 1);
  ASSERT_EQ(report.errors.size(), 4u);
  EXPECT_THAT(report.errors[0].message, HasSubstr("results[1]: inst_idx 2: trajectory[1]: unknown viewpoint 'zz'"));
  EXPECT_THAT(report.errors[1].message, HasSubstr("results[2]: inst_idx 1 repeats results[0]"));
  EXPECT_THAT(report.errors[2].message, HasSubstr("inst_idx 9 is not an episode"));
  EXPECT_THAT(report.errors[3].message, HasSubstr("inst_idx 3: no trajectory in the results"));
}

TEST_F(MetricsTest, ResultsFileRoundTripsAndIsWrittenWhole) {
  std::vector<ResultEntry> results = {{"12", {{"a", 0.5, 0.0}, {"b", 0.5, -0.5}}}};
  const std::string path = (std::filesystem::temp_directory_path() / "navchat_results_test.json").string();
  ASSERT_TRUE(WriteResults(path, results).ok());
  EXPECT_FALSE(std::filesystem::exists(path + ".tmp"));
  for (const auto& entry : std::filesystem::directory_iterator(std::filesystem::temp_directory_path())) {
    EXPECT_EQ(entry.path().filename().string().rfind("navchat_results_test.json.tmp", 0), std::string::npos)
        << "temporary file left behind: " << entry.path();
  }
  auto back = ReadResults(path);
  ASSERT_TRUE(back.ok()) << back.status();
  ASSERT_EQ(back->size(), 1u);
  EXPECT_EQ((*back)[0].inst_idx, "12");
  ASSERT_EQ((*back)[0].trajectory.size(), 2u);
  EXPECT_EQ((*back)[0].trajectory[1].viewpoint, "b");
  EXPECT_DOUBLE_EQ((*back)[0].trajectory[1].elevation, -0.5);
  auto bad = ParseResults(R"([{"inst_idx": 3, "trajectory": [["a", "north", 0]]}])", "r.json");
  EXPECT_THAT(bad.status().message(), HasSubstr("r.json: [0].trajectory[0][1]: expected a number"));
  auto numeric = ParseResults(R"([{"inst_idx": 3, "trajectory": [["a", 0, 0]]}])", "r.json");
  ASSERT_TRUE(numeric.ok());
  EXPECT_EQ((*numeric)[0].inst_idx, "3");
}

// NDH's figures by hand on the line (tasks/NDH/eval.py's definitions): planner a..d, human a..f.
TEST_F(MetricsTest, NdhPathGoalsByHand) {
  std::vector<int> traj = {0, 0, 1, 2, 2};  // a a b c c: 4 m walked, ends at c
  auto s = ScoreTrajectory(*scene_, ep_, traj, GoalKind::kEndViewpoints);
  ASSERT_TRUE(s.ok()) << s.status();
  ASSERT_EQ(s->path_goals.size(), 3u);
  // planner_path[-1] = d: 2 m from c, success; shortest 6 m, walked 4: SPL 6 / max(4, 6) = 1.
  auto planner = NdhItemOf(*s, GoalKind::kPlannerPathEnd);
  ASSERT_TRUE(planner.ok()) << planner.status();
  EXPECT_DOUBLE_EQ(planner->dist_to_end_reduction, 4.0);  // 6 m to {d, e} at a, 2 m at c
  EXPECT_DOUBLE_EQ(planner->nav_error, 2.0);
  EXPECT_DOUBLE_EQ(planner->oracle_error, 2.0);
  EXPECT_DOUBLE_EQ(planner->shortest_length, 6.0);
  EXPECT_DOUBLE_EQ(planner->length, 4.0);
  EXPECT_TRUE(planner->success);
  EXPECT_TRUE(planner->oracle_path_success);
  EXPECT_DOUBLE_EQ(planner->spl, 1.0);
  // player_path[-1] = f: c-d-e-f is 6 m, a failure; shortest a..f 10 m.
  auto player = NdhItemOf(*s, GoalKind::kPlayerPathEnd);
  ASSERT_TRUE(player.ok());
  EXPECT_DOUBLE_EQ(player->nav_error, 6.0);
  EXPECT_DOUBLE_EQ(player->oracle_error, 6.0);
  EXPECT_DOUBLE_EQ(player->shortest_length, 10.0);
  EXPECT_FALSE(player->success);
  EXPECT_FALSE(player->oracle_success);
  EXPECT_TRUE(player->oracle_path_success);  // against planner_path[-1] whatever the goal
  EXPECT_DOUBLE_EQ(player->spl, 0.0);
  // The human passed d (planner_path[-1]) after the start: the trusted path is the human's.
  EXPECT_EQ(&TrustedPath(ep_), &ep_.goal.player_path);
  auto trusted = NdhItemOf(*s, GoalKind::kTrustedPathEnd);
  ASSERT_TRUE(trusted.ok());
  EXPECT_DOUBLE_EQ(trusted->nav_error, 6.0);
  // A human who stopped at c never reached d: the trusted path is the planner's.
  Episode short_human = ep_;
  short_human.goal.player_path = {0, 1, 2};
  EXPECT_EQ(TrustedPath(short_human), short_human.goal.planner_path);
  s = ScoreTrajectory(*scene_, short_human, traj, GoalKind::kEndViewpoints);
  trusted = NdhItemOf(*s, GoalKind::kTrustedPathEnd);
  ASSERT_TRUE(trusted.ok());
  EXPECT_DOUBLE_EQ(trusted->nav_error, 2.0);
  EXPECT_TRUE(trusted->success);
  EXPECT_EQ(NdhItemOf(*s, GoalKind::kEndViewpoints).status().code(), absl::StatusCode::kInvalidArgument);
  // Not an NDH instance (no human path): no path goals, and NdhItemOf says so.
  Episode game = ep_;
  game.goal.player_path.clear();
  s = ScoreTrajectory(*scene_, game, traj, GoalKind::kEndViewpoints);
  EXPECT_TRUE(s->path_goals.empty());
  EXPECT_THAT(NdhItemOf(*s, GoalKind::kPlannerPathEnd).status().message(), HasSubstr("inst_idx 1: no planner_path score"));
}

TEST_F(MetricsTest, NdhSplWithTheGoalAtTheStartCountsOnlyStayingPut) {
  Episode ep = ep_;
  ep.goal.planner_path = {0};  // the plan is not to move
  std::vector<int> turned = {0, 0};
  auto s = ScoreTrajectory(*scene_, ep, turned, GoalKind::kEndViewpoints);
  ASSERT_TRUE(s.ok());
  EXPECT_DOUBLE_EQ(NdhItemOf(*s, GoalKind::kPlannerPathEnd)->spl, 1.0);
  std::vector<int> there_and_back = {0, 1, 0};
  s = ScoreTrajectory(*scene_, ep, there_and_back, GoalKind::kEndViewpoints);
  auto item = NdhItemOf(*s, GoalKind::kPlannerPathEnd);
  EXPECT_TRUE(item->success);
  EXPECT_DOUBLE_EQ(item->spl, 0.0);
}

TEST_F(MetricsTest, NdhScoresFileHasTheLeaderboardKeysAndIntegerIds) {
  std::vector<NdhItem> items(2);
  items[0].inst_idx = "7";
  items[0].dist_to_end_reduction = 4;
  items[0].success = true;
  items[0].spl = 0.5;
  items[1].inst_idx = "8";
  items[1].dist_to_end_reduction = 1;
  items[1].oracle_path_success = true;
  const NdhSummary m = SummarizeNdh(items);
  EXPECT_EQ(m.instances, 2);
  EXPECT_DOUBLE_EQ(m.dist_to_end_reduction, 2.5);
  EXPECT_DOUBLE_EQ(m.success_rate, 0.5);
  EXPECT_DOUBLE_EQ(m.spl, 0.25);
  EXPECT_DOUBLE_EQ(m.oracle_path_success_rate, 0.5);
  const std::string text = NdhScoresJson(GoalKind::kPlannerPathEnd, items);
  EXPECT_THAT(text, HasSubstr("\"oracle success_rate\""));
  EXPECT_THAT(text, HasSubstr("\"oracle path_success_rate\""));
  EXPECT_THAT(text, HasSubstr("\"goal\": \"planner_path\""));
  EXPECT_THAT(text, HasSubstr("\"inst_idx\": 7,"));
  // A submission names instances by the NDH file's integers; games keep their string ids.
  std::vector<ResultEntry> results = {{"12", {{"a", 0.5, 0.0}}}, {"x1", {{"a", 0, 0}}}};
  EXPECT_THAT(ResultsToJson(results, true), HasSubstr("\"inst_idx\":12,"));
  EXPECT_THAT(ResultsToJson(results, true), HasSubstr("\"inst_idx\":\"x1\""));
  EXPECT_THAT(ResultsToJson(results), HasSubstr("\"inst_idx\":\"12\""));
}

TEST_F(MetricsTest, PlannerTakesFewestNodesThenFirstInList) {
  // From a: e has 5 nodes, d has 4: d wins though e is listed first.
  EXPECT_EQ(PlannerEnd(*scene_, 0, ep_.goal.end_viewpoints), 3);
  EXPECT_THAT(PlannerPath(*scene_, 0, ep_.goal.end_viewpoints, 2), ElementsAre(0, 1, 2));
  EXPECT_THAT(PlannerPath(*scene_, 4, ep_.goal.end_viewpoints), ElementsAre(4));
  std::vector<int> tied = {5, 3};  // from e: f and d both 2 nodes: f first
  EXPECT_EQ(PlannerEnd(*scene_, 4, tied), 5);
}

}  // namespace
}  // namespace navchat::sim
