// The aggregator on hand-made records: means over scored games, failures, BLEU against the episodes'
// dialogue, and GP per question read at each exchange's nav_idx (any question spacing).
#include "engine/aggregate.h"

#include <map>

#include "gmock/gmock.h"
#include "gtest/gtest.h"

namespace navchat::engine {
namespace {

using ::testing::DoubleNear;
using ::testing::ElementsAre;
using ::testing::IsEmpty;
using ::testing::Pointwise;

v1::GameRecord Game(std::vector<int> nav_idx, std::vector<double> per_point, double gp, double oracle, bool success,
                    double spl) {
  v1::GameRecord r;
  for (int n : nav_idx) {
    v1::Exchange* e = r.add_exchanges();
    e->set_nav_idx(n);
    e->set_question("where is the plant");
    e->set_answer("go left");
  }
  v1::Score* s = r.mutable_score();
  s->set_goal_progress(gp);
  s->set_oracle_goal_progress(oracle);
  s->set_success(success);
  s->set_spl(spl);
  for (double g : per_point) s->add_gp_per_point(g);
  return r;
}

v1::Episode Episode(const std::string& id, bool with_dialogue) {
  v1::Episode ep;
  ep.set_episode_id(id);
  if (with_dialogue) {
    v1::DialogTurn* q = ep.add_history();
    q->set_speaker("navigator");
    q->set_message("where is the plant");
    v1::DialogTurn* a = ep.add_history();
    a->set_speaker("guide");
    a->set_message("go left");
  }
  return ep;
}

TEST(AggregatorTest, GpAfterEachQuestionIsReadWhereTheNextQuestionWasAsked) {
  // Questions every 3 actions: at 0, 3, 6; 8 actions in all.
  const v1::GameRecord r = Game({0, 3, 6}, {0, 1, 2, 3, 4, 5, 6, 7, 8}, 8.5, 9, false, 0);
  EXPECT_THAT(GpAfterEachQuestion(r), ElementsAre(3, 6, 8.5));
  v1::GameRecord unscored = r;
  unscored.clear_score();
  EXPECT_THAT(GpAfterEachQuestion(unscored), IsEmpty());
  v1::GameRecord old = r;  // a score without the per-point curve
  old.mutable_score()->clear_gp_per_point();
  EXPECT_THAT(GpAfterEachQuestion(old), IsEmpty());
}

TEST(AggregatorTest, MeansCountScoredGamesAndFailuresAreCounted) {
  std::vector<v1::Episode> episodes = {Episode("1", false), Episode("2", false), Episode("3", false)};
  std::map<std::string, v1::GameRecord> done = {
      {"1", Game({0, 4}, {0, 1, 2, 3, 4, 5, 6}, 6, 7, true, 0.5)},
      {"2", Game({0, 4, 8}, {0, -1, -1, -1, -2, -2, -2, -2, -3, -3}, -3, 0, false, 0)},
  };
  done["1"].set_end_reason("stopped");
  for (int k = 0; k < 6; ++k) done["1"].add_actions(v1::ACTION_FORWARD);
  done["2"].set_end_reason("max_actions");
  for (int k = 0; k < 9; ++k) done["2"].add_actions(v1::ACTION_LEFT);
  ConditionSummary c = Aggregate(v1::HISTORY_ALL, episodes, [&](const v1::Episode& ep) -> const v1::GameRecord* {
    auto it = done.find(ep.episode_id());
    return it == done.end() ? nullptr : &it->second;
  });
  EXPECT_EQ(c.history, v1::HISTORY_ALL);
  EXPECT_EQ(c.games, 3);
  EXPECT_EQ(c.failed, 1);
  EXPECT_EQ(c.scored, 2);
  EXPECT_DOUBLE_EQ(c.goal_progress, 1.5);
  EXPECT_DOUBLE_EQ(c.oracle_goal_progress, 3.5);
  EXPECT_DOUBLE_EQ(c.success, 0.5);
  EXPECT_DOUBLE_EQ(c.spl, 0.25);
  EXPECT_DOUBLE_EQ(c.stop_rate, 0.5);  // of the two played games, one stopped
  EXPECT_DOUBLE_EQ(c.mean_actions, 7.5);
  // After question 1: (4 + -2) / 2; after 2: (6 + -3) / 2; after 3: only game 2 asked it.
  EXPECT_THAT(c.gp_per_question, Pointwise(DoubleNear(1e-12), std::vector<double>{1, 1.5, -3}));
  EXPECT_DOUBLE_EQ(c.bleu_questions, -1);  // no reference dialogue
  EXPECT_DOUBLE_EQ(c.bleu_answers, -1);
}

TEST(AggregatorTest, BleuComparesWithTheEpisodesDialogue) {
  std::vector<v1::Episode> episodes = {Episode("1", true)};
  const v1::GameRecord r = Game({0}, {0, 1}, 1, 1, false, 0);
  ConditionSummary c = Aggregate(v1::HISTORY_TARGET, episodes, [&](const v1::Episode&) { return &r; });
  EXPECT_NEAR(c.bleu_questions, 1.0, 1e-9);
  EXPECT_GT(c.bleu_answers, 0.5);  // two words: smoothed
  EXPECT_LE(c.bleu_answers, 1.0);
}

TEST(AggregatorTest, NdhGamesGiveTheLeaderboardFiguresFromTheirPathGoalsAndNoBleu) {
  std::vector<v1::Episode> episodes = {Episode("7", true), Episode("8", true)};
  std::map<std::string, v1::GameRecord> records;
  for (const auto& [id, gp, planner_error, player_error] :
       {std::tuple{"7", 4.0, 2.0, 6.0}, std::tuple{"8", -1.0, 5.0, 1.0}}) {
    v1::GameRecord r = Game({}, {0, gp}, gp, gp, false, 0);
    r.mutable_options()->set_task(v1::TASK_NDH);
    r.mutable_score()->set_path_length(4);
    for (const auto& [goal, error] : {std::pair{"planner_path", planner_error}, std::pair{"player_path", player_error},
                                      std::pair{"trusted_path", player_error}}) {
      v1::PathGoalScore* p = r.mutable_score()->add_path_goals();
      p->set_goal(goal);
      p->set_nav_error(error);
      p->set_oracle_nav_error(error);
      p->set_success(error < 3);
      p->set_oracle_success(error < 3);
      p->set_spl(error < 3 ? 0.5 : 0);
      p->set_shortest_length(6);
    }
    records[id] = r;
  }
  auto find = [&](const v1::Episode& ep) { return &records.at(ep.episode_id()); };
  ConditionSummary c = Aggregate(v1::HISTORY_ALL, episodes, find);  // against planner_path by default
  EXPECT_TRUE(c.ndh);
  EXPECT_DOUBLE_EQ(c.bleu_questions, -1);  // the dialogue was the people's own
  EXPECT_DOUBLE_EQ(c.bleu_answers, -1);
  ASSERT_EQ(c.ndh_items.size(), 2u);
  EXPECT_EQ(c.ndh_items[0].inst_idx, "7");
  EXPECT_DOUBLE_EQ(c.ndh_summary.dist_to_end_reduction, 1.5);
  EXPECT_DOUBLE_EQ(c.ndh_summary.nav_error, 3.5);
  EXPECT_DOUBLE_EQ(c.ndh_summary.success_rate, 0.5);
  EXPECT_DOUBLE_EQ(c.ndh_summary.oracle_path_success_rate, 0.5);
  EXPECT_DOUBLE_EQ(c.ndh_summary.spl, 0.25);
  EXPECT_DOUBLE_EQ(c.ndh_summary.length, 4);
  c = Aggregate(v1::HISTORY_ALL, episodes, find, sim::GoalKind::kPlayerPathEnd);
  EXPECT_DOUBLE_EQ(c.ndh_summary.nav_error, 3.5);
  EXPECT_TRUE(c.ndh_items[1].success);
  EXPECT_FALSE(c.ndh_items[0].success);
  EXPECT_TRUE(c.ndh_items[0].oracle_path_success);  // against planner_path[-1] whatever the goal
  EXPECT_TRUE(c.ndh_errors.empty());
  records["8"].mutable_score()->clear_path_goals();  // a score without them is no NDH figure
  EXPECT_EQ(NdhItemOf("8", records["8"].score(), sim::GoalKind::kPlannerPathEnd).status().code(),
            absl::StatusCode::kFailedPrecondition);
  // ... and the aggregate says so, naming the instance, instead of a mean over the others.
  c = Aggregate(v1::HISTORY_ALL, episodes, find);
  ASSERT_EQ(c.ndh_items.size(), 1u);
  ASSERT_EQ(c.ndh_errors.size(), 1u);
  EXPECT_THAT(c.ndh_errors[0], ::testing::HasSubstr("inst_idx 8: no planner_path score"));
}

}  // namespace
}  // namespace navchat::engine
