// navchat human rate's study, files and figures without the page (the page: tests/browser/human_rate_test.mjs).
#include "clients/human_rate.h"

#include <unistd.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <set>
#include <sstream>

#include "gmock/gmock.h"
#include "gtest/gtest.h"

namespace navchat::clients::rate {
namespace {

using ::testing::HasSubstr;

class HumanRateTest : public ::testing::Test {
 protected:
  void SetUp() override {
    char tmpl[] = "/tmp/navchat-rate-test-XXXXXX";
    dir_ = ::mkdtemp(tmpl);
  }
  void TearDown() override { std::filesystem::remove_all(dir_); }
  std::string Write(const std::string& name, const std::string& text) {
    const std::string path = dir_ + "/" + name;
    std::ofstream(path, std::ios::binary) << text;
    return path;
  }
  static std::string Read(const std::string& path) {
    std::ifstream in(path, std::ios::binary);
    std::stringstream s;
    s << in.rdbuf();
    return s.str();
  }
  // A games.jsonl line as navchat eval writes it (the fields LoadGames reads).
  static std::string Game(const std::string& id, const std::string& q, const std::string& a, bool ok = true,
                          const std::string& history = "all", const std::string& target = "plant") {
    if (!ok) return "{\"history\":\"" + history + "\",\"episode_id\":\"" + id + "\",\"ok\":false,\"error\":\"x\"}\n";
    return "{\"history\":\"" + history + "\",\"episode_id\":\"" + id + "\",\"ok\":true,\"record\":{\"episode_id\":\"" + id +
           "\",\"scan\":\"s1\",\"target\":\"" + target + "\",\"exchanges\":[{\"question\":\"" + q + "\",\"answer\":\"" + a +
           "\"},{\"nav_idx\":4,\"question\":\"" + q + " again\",\"answer\":\"" + a + " again\"}]}}\n";
  }
  std::string dir_;
};

TEST(HumanRateWilsonTest, MatchesTheScoreIntervalAtKnownPoints) {
  // 57 of 100: the score interval's textbook value (0.4721, 0.6627).
  Proportion p = Wilson(57, 100);
  EXPECT_DOUBLE_EQ(p.p, 0.57);
  EXPECT_NEAR(p.lo, 0.4721, 5e-4);
  EXPECT_NEAR(p.hi, 0.6627, 5e-4);
  // The ends: 0 of 10 is [0, 0.2775], 10 of 10 is [0.7225, 1]; never outside [0, 1].
  EXPECT_DOUBLE_EQ(Wilson(0, 10).lo, 0);
  EXPECT_NEAR(Wilson(0, 10).hi, 0.2775, 5e-4);
  EXPECT_NEAR(Wilson(10, 10).lo, 0.7225, 5e-4);
  EXPECT_NEAR(Wilson(10, 10).hi, 1, 1e-12);
  EXPECT_EQ(Wilson(0, 0).n, 0);
  EXPECT_DOUBLE_EQ(Wilson(0, 0).hi, 0);
}

TEST_F(HumanRateTest, GamesFilesAreReadPerConditionAndRefusedNamingFileAndLine) {
  const std::string good = Write("a.jsonl", Game("1", "where now?", "go left") + Game("2", "", "", false) +
                                               Game("3", "q\\u0001  with\\ttabs", "a"));
  LoadStats stats;
  auto g = LoadGames(good, "", &stats);
  ASSERT_TRUE(g.ok()) << g.status();
  ASSERT_EQ(g->size(), 2u);
  EXPECT_EQ(stats.failed, 1);
  EXPECT_EQ(g->at("1").turns.size(), 4u);
  EXPECT_TRUE(g->at("1").turns[0].navigator);
  EXPECT_EQ(g->at("1").turns[1].text, "go left");
  EXPECT_EQ(g->at("3").turns[0].text, "q with tabs") << "control characters dropped, whitespace collapsed";

  auto bad = [&](const std::string& text) {
    const std::string path = Write("bad.jsonl", text);
    auto r = LoadGames(path, "", nullptr);
    EXPECT_EQ(r.status().code(), absl::StatusCode::kInvalidArgument);
    return std::string(r.status().message());
  };
  EXPECT_THAT(bad(Game("1", "q", "a") + "{not json\n"), HasSubstr("bad.jsonl:2: not a JSON object"));
  EXPECT_THAT(bad(Game("1", "q", "a") + "\n" + Game("1", "q", "a")), HasSubstr("bad.jsonl:3: episode '1' (history all) again: first at line 1"));
  EXPECT_THAT(bad("{\"history\":\"all\",\"episode_id\":\"1\",\"ok\":true,\"record\":{\"exchanges\":7}}\n"),
              HasSubstr("bad.jsonl:1: record: not a GameRecord"));
  EXPECT_THAT(bad("{\"history\":\"all\",\"episode_id\":\"1\",\"ok\":\"yes\"}\n"), HasSubstr("bad.jsonl:1: ok:"));
  EXPECT_THAT(bad(Game("1", "q", "a", true, "all") + Game("1", "q", "a", true, "target")),
              HasSubstr("several history conditions (all, target): choose one with --history"));
  // With --history, the one condition is taken and the others counted.
  const std::string two = Write("two.jsonl", Game("1", "q", "a", true, "all") + Game("1", "t", "u", true, "target"));
  LoadStats s2;
  auto t = LoadGames(two, "target", &s2);
  ASSERT_TRUE(t.ok()) << t.status();
  EXPECT_EQ(t->at("1").turns[0].text, "t");
  EXPECT_EQ(s2.other_history, 1);
  EXPECT_EQ(LoadGames(dir_ + "/none.jsonl", "", nullptr).status().code(), absl::StatusCode::kNotFound);
}

TEST_F(HumanRateTest, AnNdhEpisodesHumanDialogueIsItsGamesTurnsFromItsStart) {
  // One game (game_idx 7) in three instances; each instance's dialog_history is what came before it.
  const std::string ndh = Write("ndh.json", R"([
    {"inst_idx": 10, "game_idx": 7, "scan": "s1", "target": "plant", "dialog_history": []},
    {"inst_idx": 11, "game_idx": 7, "scan": "s1", "target": "plant", "dialog_history": [
      {"nav_idx": 0, "role": "navigator", "message": "Q1"}, {"nav_idx": 0, "role": "oracle", "message": "A1"}]},
    {"inst_idx": 12, "game_idx": 7, "scan": "s1", "target": "plant", "dialog_history": [
      {"nav_idx": 0, "role": "navigator", "message": "Q1"}, {"nav_idx": 0, "role": "oracle", "message": "A1"},
      {"nav_idx": 3, "role": "navigator", "message": "Q2"}, {"nav_idx": 3, "role": "oracle", "message": "A2"}]},
    {"idx": 20, "scan": "s2", "target": "sink", "dialog_history": [
      {"nav_idx": 0, "role": "navigator", "message": "where?"}, {"nav_idx": 0, "role": "oracle", "message": "there"}]}])");
  auto r = LoadReferences(ndh, nullptr);
  ASSERT_TRUE(r.ok()) << r.status();
  auto texts = [&](const std::string& id) {
    std::vector<std::string> out;
    for (const Turn& t : r->at(id).turns) out.push_back(t.text);
    return out;
  };
  EXPECT_EQ(texts("10"), (std::vector<std::string>{"Q1", "A1", "Q2", "A2"}));
  EXPECT_EQ(texts("11"), (std::vector<std::string>{"Q2", "A2"}));
  EXPECT_TRUE(texts("12").empty()) << "the file does not carry the last instance's own exchange";
  EXPECT_EQ(texts("20"), (std::vector<std::string>{"where?", "there"})) << "a CVDN game: its whole dialogue";
  const std::string bad = Write("bad.json", R"([{"idx": 1, "scan": "s", "target": "t", "dialog_history": [{"role": "pilot", "message": "x"}]}])");
  EXPECT_THAT(std::string(LoadReferences(bad, nullptr).status().message()),
              HasSubstr("bad.json: element 0: dialog_history[0].role 'pilot'"));
}

TEST_F(HumanRateTest, RatersGetDistinctItemsInOrdersOfTheirOwnCoveringTheDeckEvenly) {
  std::string a, b;
  for (int i = 1; i <= 10; ++i) {
    a += Game(std::to_string(i), "where is the plant " + std::to_string(i) + "?", "go left");
    if (i != 4) b += Game(std::to_string(i), "which way " + std::to_string(i) + "?", "right");
  }
  a += Game("11", "only in A", "x");
  StudyOptions o;
  o.games[0] = Write("a.jsonl", a);
  o.games[1] = Write("b.jsonl", b);
  o.raters = 3;
  o.per_rater = 6;
  o.seed = 42;
  auto s = BuildStudy(o);
  ASSERT_TRUE(s.ok()) << s.status();
  EXPECT_EQ(s->episodes.size(), 9u);  // 4 has no game in B, 11 neither
  EXPECT_EQ(s->skipped.at("no ok game in B"), 2);
  ASSERT_EQ(s->items.size(), 9u);
  std::map<int, int> dealt;
  for (const Rater& r : s->raters) {
    ASSERT_EQ(r.items.size(), 6u);
    EXPECT_EQ(std::set<int>(r.items.begin(), r.items.end()).size(), 6u) << r.seat << ": an item twice";
    for (int i : r.items) ++dealt[i];
  }
  // 3 raters x 6 = 18 = 2 x 9: every item twice.
  ASSERT_EQ(dealt.size(), 9u);
  for (const auto& [item, times] : dealt) EXPECT_EQ(times, 2) << "item " << item;
  EXPECT_NE(s->raters[0].items, s->raters[1].items);
  EXPECT_NE(s->raters[0].token, s->raters[1].token);
  // The same seed deals the same decks (tokens aside); another seed others.
  auto again = BuildStudy(o);
  ASSERT_TRUE(again.ok());
  for (int r = 0; r < 3; ++r) {
    EXPECT_EQ(again->raters[r].items, s->raters[r].items);
    EXPECT_EQ(again->raters[r].swapped, s->raters[r].swapped);
  }
  o.seed = 43;
  EXPECT_NE(BuildStudy(o)->raters[0].items, s->raters[0].items);
  // A rater added later continues the dealing; one fewer is refused.
  Study grown = *s;
  ASSERT_TRUE(GrowRaters(grown, 4).ok());
  EXPECT_EQ(grown.raters[3].seat, "r4");
  EXPECT_EQ(grown.raters[0].items, s->raters[0].items);
  EXPECT_THAT(std::string(GrowRaters(grown, 2).message()), HasSubstr("the study has 4 already"));
  // study.json round trip.
  auto back = StudyFromJson(StudyToJson(*s), "study.json");
  ASSERT_TRUE(back.ok()) << back.status();
  EXPECT_EQ(StudyToJson(*back), StudyToJson(*s));
}

TEST_F(HumanRateTest, JudgementsAreReadInOrderOnceEachAndATornLastLineIsCut) {
  std::string a, b;
  for (int i = 1; i <= 3; ++i) {
    a += Game(std::to_string(i), "qa" + std::to_string(i), "aa");
    b += Game(std::to_string(i), "qb" + std::to_string(i), "ab");
  }
  StudyOptions o;
  o.games[0] = Write("a.jsonl", a);
  o.games[1] = Write("b.jsonl", b);
  o.raters = 1;
  o.seed = 3;
  auto s = BuildStudy(o);
  ASSERT_TRUE(s.ok()) << s.status();
  const Rater& r = s->raters[0];
  auto judgement = [&](int position, int grammatical) {
    const Item& it = s->items[r.items[position - 1]];
    Judgement j;
    j.rater = r.seat;
    j.position = position;
    j.episode = s->episodes[it.episode].id;
    j.pair[0] = it.pair[0];
    j.pair[1] = it.pair[1];
    const bool sw = r.swapped[position - 1];
    j.shown[0] = it.pair[sw ? 1 : 0];
    j.shown[1] = it.pair[sw ? 0 : 1];
    j.grammatical = grammatical;
    j.fluent = -1;
    j.time = "2026-12-18T00:00:00.000Z";
    return JudgementLine(j);
  };
  const std::string path = dir_ + "/judgements.jsonl";
  ASSERT_TRUE(AppendLine(path, judgement(1, kA)).ok());
  ASSERT_TRUE(AppendLine(path, judgement(2, kB)).ok());
  const std::string whole = Read(path);
  // A kill in the middle of a write: the line is dropped (and with repair cut from the file).
  std::ofstream(path, std::ios::app) << judgement(3, -1).substr(0, 20);
  size_t dropped = 0;
  auto js = LoadJudgements(path, *s, false, &dropped);
  ASSERT_TRUE(js.ok()) << js.status();
  EXPECT_EQ(js->size(), 2u);
  EXPECT_EQ(dropped, 20u);
  EXPECT_EQ(Read(path).size(), whole.size() + 20) << "without repair the file is left as it is";
  ASSERT_TRUE(LoadJudgements(path, *s, true, &dropped).ok());
  EXPECT_EQ(Read(path), whole);
  ASSERT_TRUE(AppendLine(path, judgement(3, -1)).ok());
  js = LoadJudgements(path, *s, true, &dropped);
  ASSERT_TRUE(js.ok());
  EXPECT_EQ(js->size(), 3u);
  EXPECT_EQ(dropped, 0u);

  const std::vector<PairSummary> sum = Summarize(*s, *js);
  ASSERT_EQ(sum.size(), 2u);  // A vs B: grammatical, fluent
  EXPECT_EQ(sum[0].n, 3);
  EXPECT_EQ(sum[0].x_better, 1);
  EXPECT_EQ(sum[0].y_better, 1);
  EXPECT_EQ(sum[0].equal, 1);
  EXPECT_EQ(sum[0].x_at_least_y.k, 2);
  EXPECT_EQ(sum[1].equal, 3);

  // Twice, out of order, or not this study's: refused naming the line.
  const std::string twice = Write("twice.jsonl", judgement(1, kA) + "\n" + judgement(1, kB) + "\n");
  EXPECT_THAT(std::string(LoadJudgements(twice, *s, false, nullptr).status().message()),
              HasSubstr("twice.jsonl:2: r1's position 1 is judged twice"));
  const std::string skip = Write("skip.jsonl", judgement(2, kA) + "\n");
  EXPECT_THAT(std::string(LoadJudgements(skip, *s, false, nullptr).status().message()),
              HasSubstr("skip.jsonl:1: r1's position 2 out of order (1 is next)"));
  std::string other = judgement(1, kA);
  other.replace(other.find("\"r1\""), 4, "\"r9\"");
  const std::string foreign = Write("foreign.jsonl", other + "\n");
  EXPECT_THAT(std::string(LoadJudgements(foreign, *s, false, nullptr).status().message()),
              HasSubstr("foreign.jsonl:1: rater 'r9' is not in the study"));
  // A position past int's range is refused, not wrapped round to an accepted one (2^32 + 1 → 1).
  std::string wrapped = judgement(1, kA);
  wrapped.replace(wrapped.find("\"position\":1"), 12, "\"position\":4294967297");
  const std::string huge = Write("huge.jsonl", wrapped + "\n");
  EXPECT_THAT(std::string(LoadJudgements(huge, *s, false, nullptr).status().message()),
              HasSubstr("huge.jsonl:1: position: 4294967297, expected an integer from 1"));
}

}  // namespace
}  // namespace navchat::clients::rate
