#include "simulator/episode.h"

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "simulator/sample_world.h"
#include "simulator/test_graphs.h"

namespace navchat::sim {
namespace {

using ::testing::ElementsAre;
using ::testing::HasSubstr;

std::shared_ptr<const World> PlusWorld() {
  WorldFiles files;
  files.connectivity.emplace_back("plus", testing::PlusGraph());
  auto world = LoadWorldFromFiles(files);
  EXPECT_TRUE(world.ok()) << world.status();
  return *world;
}

constexpr char kNdh[] = R"([{
  "inst_idx": 7, "game_idx": 3, "scan": "plus", "target": "plant",
  "start_pano": {"heading": 1.0, "elevation": 17.5, "pano": "n"},
  "nav_history": ["e", "c", "n"],
  "dialog_history": [{"nav_idx": 1, "role": "navigator", "message": "where now?"},
                     {"nav_idx": 1, "role": "oracle", "message": "go north."}],
  "player_path": ["n", "c", "w"], "planner_path": ["n", "c", "w"], "end_panos": ["w", "s"],
  "R2R_success": 1, "R2R_spl": 0.3333, "R2R_oracle_success": 1, "R2R_oracle_spl": 0.5}])";

TEST(EpisodeTest, ParsesNdhWithThePublicAndTheGoalApart) {
  auto world = PlusWorld();
  auto eps = ParseEpisodes(kNdh, "ndh.json", *world);
  ASSERT_TRUE(eps.ok()) << eps.status();
  ASSERT_EQ(eps->size(), 1u);
  const Episode& ep = (*eps)[0];
  const Scene& s = *world->Find("plus");
  EXPECT_EQ(ep.view.id, "7");
  EXPECT_EQ(ep.view.kind, EpisodeKind::kNdh);
  EXPECT_EQ(ep.view.start_viewpoint, *s.Find("n"));
  EXPECT_DOUBLE_EQ(ep.view.start_heading, 1.0);
  EXPECT_EQ(ep.view.game_idx, 3);
  ASSERT_EQ(ep.view.history.size(), 2u);
  EXPECT_EQ(ep.view.history[1].speaker, Speaker::kGuide);
  EXPECT_EQ(ep.view.history[1].message, "go north.");
  EXPECT_THAT(ep.goal.end_viewpoints, ElementsAre(*s.Find("w"), *s.Find("s")));
  EXPECT_EQ(ep.goal.r2r_success, 1.0);
}

TEST(EpisodeTest, ParsesCvdnGamesWithTheHumanDialogueAsReference) {
  auto world = LoadWorldFromFiles(SampleWorldFiles().world);
  ASSERT_TRUE(world.ok());
  auto eps = ParseEpisodes(SampleWorldFiles().episodes_json, "sample_games.json", **world);
  ASSERT_TRUE(eps.ok()) << eps.status();
  ASSERT_EQ(eps->size(), 2u);
  const Episode& ep = (*eps)[0];
  EXPECT_EQ(ep.view.kind, EpisodeKind::kCvdnGame);
  EXPECT_TRUE(ep.view.history.empty());  // the game's own dialogue is not the navigator's input
  EXPECT_EQ(ep.goal.reference_dialog.size(), 2u);
  EXPECT_EQ(ep.view.start_viewpoint, ep.goal.player_path.front());
  EXPECT_NEAR(ep.view.start_heading, M_PI, 1e-12);
}

// Found by fuzz_episodes (bench/fuzz.sh): a number too large for a double made the error message's second
// parser (nlohmann, asked for a line and column) throw out_of_range, which nothing caught: the loader, and
// so navchat-sim at start-up or on a LoadEpisodes call, terminated.
TEST(EpisodeTest, ANumberTooLargeIsAnErrorNotACrash) {
  auto world = PlusWorld();
  for (const std::string text : {"[{\"inst_idx\": 1e142845343}]", "[1e999999]", "{\"a\": -9e10167}"}) {
    auto eps = ParseEpisodes(text, "big.json", *world);
    ASSERT_FALSE(eps.ok()) << text;
    EXPECT_THAT(eps.status().message(), HasSubstr("big.json: invalid JSON")) << text;
  }
}

TEST(EpisodeTest, BadEpisodesNameFileElementAndField) {
  auto world = PlusWorld();
  auto check = [&](const std::string& from, const std::string& to, const std::string& expected) {
    std::string text = kNdh;
    size_t pos = text.find(from);
    ASSERT_NE(pos, std::string::npos) << from;
    text.replace(pos, from.size(), to);
    auto eps = ParseEpisodes(text, "ndh.json", *world);
    ASSERT_FALSE(eps.ok()) << from;
    EXPECT_THAT(eps.status().message(), HasSubstr(expected)) << from;
  };
  check(R"("planner_path": ["n", "c", "w"])", R"("planner_path": ["n", "q", "w"])",
        "ndh.json: [0].planner_path[1]: unknown viewpoint 'q' in scan plus");
  check(R"("end_panos": ["w", "s"])", R"("end_panos": ["w", "x"])",
        "ndh.json: [0].end_panos[1]: viewpoint 'x' of scan plus is not included");
  check(R"("scan": "plus")", R"("scan": "mars")", "ndh.json: [0].scan: scan 'mars' is not loaded");
  check(R"("target": "plant")", R"("target": 5)", "ndh.json: [0].target: expected a string, got a number");
  check(R"("role": "oracle")", R"("role": "cat")", "ndh.json: [0].dialog_history[1].role: 'cat'");
  check(R"("heading": 1.0)", R"("heading": "north")", "ndh.json: [0].start_pano.heading: expected a number");
  check(R"("end_panos": ["w", "s"],)", "", "ndh.json: [0].end_panos: missing");
  check("}]", "", "ndh.json: invalid JSON");
}

TEST(EpisodeTest, MissingFileIsNotFound) {
  auto world = PlusWorld();
  auto eps = LoadEpisodes("/nonexistent/val_seen.json", *world);
  EXPECT_EQ(eps.status().code(), absl::StatusCode::kNotFound);
  EXPECT_THAT(eps.status().message(), HasSubstr("/nonexistent/val_seen.json: cannot open file"));
}

TEST(EpisodeTest, GameSetupsComeFromTargetTuples) {
  auto world = LoadWorldFromFiles(SampleWorldFiles().world);
  ASSERT_TRUE(world.ok());
  std::vector<Episode> eps = GameSetupEpisodes(**world);
  ASSERT_FALSE(eps.empty());
  for (const Episode& ep : eps) {
    EXPECT_EQ(ep.view.target, "plant");
    EXPECT_FALSE(ep.goal.end_viewpoints.empty());
  }
}

}  // namespace
}  // namespace navchat::sim
