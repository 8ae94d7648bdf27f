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

}  // namespace
}  // namespace navchat::engine
