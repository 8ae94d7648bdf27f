// Tests on the real data (NAVCHAT_DATA_DIR, default ../shared/data). Without it they skip with one line
// saying how to fetch it; ctest's RealDataPresent (`navchat data verify`) is the test that then fails.
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <random>

#include "absl/container/flat_hash_map.h"
#include "absl/container/flat_hash_set.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "clients/map_render.h"
#include "nlohmann/json.hpp"
#include "opencv2/core.hpp"
#include "opencv2/imgcodecs.hpp"
#include "simulator/house_gen.h"
#include "simulator/scripted.h"
#include "simulator/bleu.h"
#include "simulator/episode.h"
#include "simulator/json_util.h"
#include "simulator/metrics.h"
#include "simulator/nav_state.h"
#include "simulator/planner.h"
#include "simulator/world.h"

namespace navchat {
namespace {

namespace fs = std::filesystem;

std::string DataDir() {
  const char* env = std::getenv("NAVCHAT_DATA_DIR");
  return env && *env ? env : NAVCHAT_DEFAULT_DATA_DIR;  // the configured NAVCHAT_DATA_DIR
}

#define REQUIRE_DATA()                                                                                  \
  do {                                                                                                  \
    if (!fs::is_directory(DataDir() + "/matterport/connectivity")) {                                    \
      GTEST_SKIP() << "real data missing at '" << DataDir() << "': run `navchat data fetch --out DIR`, " \
                   << "then NAVCHAT_DATA_DIR=DIR cmake -S . -B build (docs/data.md)";                   \
    }                                                                                                   \
  } while (false)

class RealDataTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    if (!fs::is_directory(DataDir() + "/matterport/connectivity")) return;
    auto world = sim::LoadWorld({.connectivity_dir = DataDir() + "/matterport/connectivity",
                                 .annotations_dir = DataDir() + "/cvdn"});
    ASSERT_TRUE(world.ok()) << world.status();
    world_ = new std::shared_ptr<const sim::World>(*world);
    auto episodes = sim::LoadEpisodes(DataDir() + "/ndh/val_seen.json", **world_);
    ASSERT_TRUE(episodes.ok()) << episodes.status();
    episodes_ = new std::vector<sim::Episode>(*std::move(episodes));
  }
  const sim::World& world() { return **world_; }
  const std::vector<sim::Episode>& episodes() { return *episodes_; }

  static std::shared_ptr<const sim::World>* world_;
  static std::vector<sim::Episode>* episodes_;
};
std::shared_ptr<const sim::World>* RealDataTest::world_ = nullptr;
std::vector<sim::Episode>* RealDataTest::episodes_ = nullptr;

TEST_F(RealDataTest, AllNinetyGraphsLoadWithTheirCounts) {
  REQUIRE_DATA();
  int included = 0, edges = 0, isolated = 0;
  for (const auto& scene : world().scenes()) {
    included += scene->num_included();
    edges += scene->num_edges();
    for (int i = 0; i < scene->num_viewpoints(); ++i) {
      if (scene->viewpoint(i).included && scene->Neighbors(i).empty()) ++isolated;
    }
  }
  EXPECT_EQ(world().scenes().size(), 90u);
  EXPECT_EQ(included, 10567);
  EXPECT_EQ(edges, 21468);
  EXPECT_EQ(isolated, 8);
}

TEST_F(RealDataTest, EveryUnobstructedRelationIsSymmetric) {
  REQUIRE_DATA();
  long pairs = 0, asymmetric = 0;
  for (const auto& entry : fs::directory_iterator(DataDir() + "/matterport/connectivity")) {
    auto text = sim::json::ReadFile(entry.path().string());
    ASSERT_TRUE(text.ok());
    auto data = sim::ParseConnectivity("x", *text, entry.path().string());
    ASSERT_TRUE(data.ok()) << data.status();
    const size_t n = data->viewpoints.size();
    std::vector<std::vector<char>> un(n, std::vector<char>(n, 0));
    for (size_t i = 0; i < n; ++i) {
      for (int j : data->unobstructed[i]) un[i][j] = 1;
    }
    for (size_t i = 0; i < n; ++i) {
      for (size_t j = 0; j < n; ++j) {
        if (un[i][j]) {
          ++pairs;
          if (!un[j][i]) ++asymmetric;
        }
      }
    }
  }
  EXPECT_GT(pairs, 0);
  EXPECT_EQ(asymmetric, 0);
}

TEST_F(RealDataTest, PlannerReproducesEveryNdhPlannerPath) {
  REQUIRE_DATA();
  ASSERT_EQ(episodes().size(), 382u);
  int same = 0;
  for (const sim::Episode& ep : episodes()) {
    const sim::Scene& scene = *world().Find(ep.view.scan);
    ASSERT_FALSE(ep.goal.planner_path.empty());
    const std::vector<int> path = sim::PlannerPath(scene, ep.goal.planner_path[0], ep.goal.end_viewpoints);
    if (path == ep.goal.planner_path) {
      ++same;
    } else {
      ADD_FAILURE() << "inst_idx " << ep.view.id << ": planner path differs";
    }
  }
  EXPECT_EQ(same, 382);
}

TEST_F(RealDataTest, ScoringHumanPathsReproducesTheFileMetrics) {
  REQUIRE_DATA();
  int success_same = 0, oracle_same = 0, quirk_same = 0;
  double spl_sum = 0;
  for (const sim::Episode& ep : episodes()) {
    const sim::Scene& scene = *world().Find(ep.view.scan);
    auto score = sim::ScoreTrajectory(scene, ep, ep.goal.player_path, sim::GoalKind::kPlannerPathEnd);
    ASSERT_TRUE(score.ok()) << score.status();
    ASSERT_TRUE(ep.goal.r2r_success && ep.goal.r2r_oracle_success && ep.goal.r2r_spl);
    success_same += score->success == (*ep.goal.r2r_success != 0);
    oracle_same += score->oracle_success == (*ep.goal.r2r_oracle_success != 0);
    // The file's R2R_spl is R2R_success / len(player_path), not SPL.
    quirk_same += std::abs(*ep.goal.r2r_spl - *ep.goal.r2r_success / ep.goal.player_path.size()) < 1e-9;
    spl_sum += score->spl;
  }
  EXPECT_EQ(success_same, 382);
  EXPECT_EQ(oracle_same, 382);
  EXPECT_EQ(quirk_same, 382);
  std::cout << "NDH val_seen human paths vs planner_path[-1]: mean SPL " << spl_sum / 382 << "\n";
}

TEST_F(RealDataTest, GoalProgressCeilingOverTheGames) {
  REQUIRE_DATA();
  // A game starts where its navigator started: nav_history[0], or the start of a game-start instance.
  absl::flat_hash_map<int, double> ceiling;
  for (const sim::Episode& ep : episodes()) {
    const sim::Scene& scene = *world().Find(ep.view.scan);
    const int start = ep.view.nav_history.empty() ? ep.view.start_viewpoint : ep.view.nav_history.front();
    const double c = sim::DistanceToNearest(scene, start, ep.goal.end_viewpoints);
    auto [it, fresh] = ceiling.emplace(ep.view.game_idx, c);
    if (!fresh) EXPECT_NEAR(it->second, c, 1e-9) << "game " << ep.view.game_idx << " has two starts";
  }
  ASSERT_EQ(ceiling.size(), 94u);
  double sum = 0;
  for (const auto& [game, c] : ceiling) sum += c;
  const double mean = sum / ceiling.size();
  RecordProperty("mean_gp_ceiling_m", std::to_string(mean));
  std::cout << "mean GP ceiling over the 94 val_seen games: " << mean << " m\n";
  EXPECT_GT(mean, 5.0);
  EXPECT_LT(mean, 40.0);
}

TEST_F(RealDataTest, BleuEqualsNltkOnHumanQuestionsAgainstAnswers) {
  REQUIRE_DATA();
  // Unique (game, turn) question -> answer pairs; questions of at least 4 tokens.
  absl::flat_hash_set<std::string> seen;
  std::vector<std::vector<std::string>> hyps;
  std::vector<std::vector<std::vector<std::string>>> refs;
  nlohmann::json pairs = nlohmann::json::array();
  for (const sim::Episode& ep : episodes()) {
    const auto& turns = ep.view.history;
    for (size_t k = 0; k + 1 < turns.size(); ++k) {
      if (turns[k].speaker != sim::Speaker::kNavigator || turns[k + 1].speaker != sim::Speaker::kGuide) continue;
      if (!seen.insert(std::to_string(ep.view.game_idx) + "/" + std::to_string(k)).second) continue;
      std::vector<std::string> q = sim::SplitSentence(turns[k].message);
      std::vector<std::string> a = sim::SplitSentence(turns[k + 1].message);
      if (q.size() < 4) continue;
      pairs.push_back({q, a});
      hyps.push_back(std::move(q));
      refs.push_back({std::move(a)});
    }
  }
  ASSERT_GT(hyps.size(), 200u);
  const sim::BleuResult ours = sim::CorpusBleu(hyps, refs);
  const std::string path = (fs::temp_directory_path() / "navchat_bleu_pairs.json").string();
  std::ofstream(path) << pairs.dump();
  const std::string cmd =
      std::string(NAVCHAT_PYTHON) + " " + NAVCHAT_NLTK_SCRIPT + " " + path;
  FILE* pipe = popen(cmd.c_str(), "r");
  ASSERT_NE(pipe, nullptr);
  char buffer[256] = {0};
  const bool read = fgets(buffer, sizeof buffer, pipe) != nullptr;
  const int rc = pclose(pipe);
  ASSERT_TRUE(read && rc == 0) << "'" << cmd << "' failed (is python3-nltk installed?)";
  const double nltk = std::stod(buffer);
  std::cout << hyps.size() << " pairs: navchat BLEU " << ours.bleu << ", NLTK " << nltk << "\n";
  EXPECT_NEAR(ours.bleu, nltk, 1e-6);
  EXPECT_GT(ours.bleu, 0.0);
}

TEST_F(RealDataTest, RandomWalksNeverLeaveTheGraph) {
  REQUIRE_DATA();
  std::mt19937 rng(7);
  for (const auto& scene : world().scenes()) {
    std::vector<int> starts;
    for (int i = 0; i < scene->num_viewpoints(); ++i) {
      if (scene->viewpoint(i).included) starts.push_back(i);
    }
    auto fresh = [&] {
      return *sim::NavState::Start(scene.get(), starts[rng() % starts.size()], (rng() % 12) * sim::kAngleStep);
    };
    sim::NavState s = fresh();
    int moves = 0;
    for (int step = 0; step < 10000; ++step) {
      const auto action = static_cast<sim::Action>(rng() % sim::kNumActions);
      const int before = s.viewpoint();
      const bool had_forward = !s.Navigable().empty();
      absl::Status st = s.Apply(action);
      if (action == sim::Action::kForward) {
        ASSERT_EQ(st.ok(), had_forward) << st;
      } else {
        ASSERT_TRUE(st.ok()) << st;
      }
      ASSERT_TRUE(scene->viewpoint(s.viewpoint()).included);
      if (s.viewpoint() != before) {
        ASSERT_TRUE(scene->Adjacent(before, s.viewpoint())) << scene->scan();
        ++moves;
      }
      if (s.stopped()) s = fresh();
    }
    EXPECT_GT(moves, 100) << scene->scan();
  }
}

// The scripted guide on the real houses: room types inferred from the CVDN objects, the planner path
// from each of the 382 NDH val_seen positions (after the episode's navigation history).
TEST_F(RealDataTest, TheScriptedGuideAnswersAtEveryNdhPosition) {
  REQUIRE_DATA();
  ASSERT_EQ(episodes().size(), 382u);
  const sim::ScriptedGuide guide(1);
  const sim::ScriptedQuestioner questioner(1);
  int answered = 0, mentions_room = 0;
  for (const sim::Episode& ep : episodes()) {
    const sim::Scene& scene = *world().Find(ep.view.scan);
    const int at = ep.view.start_viewpoint;
    const std::vector<int> path = sim::PlannerPath(scene, at, ep.goal.end_viewpoints);
    ASSERT_FALSE(path.empty()) << ep.view.id;
    const int view = sim::ViewIndex(sim::HeadingStep(ep.view.start_heading), 1);
    const std::string question = questioner.Ask(scene, at, view, ep.view.target, 0);
    const std::string answer =
        guide.Answer(scene, at, ep.view.start_heading, path, ep.view.target, ep.goal.end_viewpoints, question);
    ASSERT_FALSE(answer.empty()) << ep.view.id;
    EXPECT_EQ(answer.back(), '.') << ep.view.id << ": " << answer;
    EXPECT_EQ(question.back(), '?') << ep.view.id << ": " << question;
    mentions_room += answer.find("room") != std::string::npos || answer.find("hallway") != std::string::npos ||
                     answer.find("the stairs") != std::string::npos || answer.find("kitchen") != std::string::npos;
    ++answered;
  }
  EXPECT_EQ(answered, 382);
  EXPECT_GT(mentions_room, 100);
}

TEST_F(RealDataTest, RealRoomsGetTypesInferredFromTheirObjects) {
  REQUIRE_DATA();
  int rooms = 0, typed = 0, bathrooms_with_toilets = 0, toilets = 0;
  for (const auto& scene : world().scenes()) {
    for (const sim::Room& room : scene->rooms()) {
      ++rooms;
      typed += !room.category.empty();
      if (!room.category.empty()) EXPECT_TRUE(room.category_inferred);
    }
    for (const sim::ObjectPlacement& o : scene->objects()) {
      if (o.category != "toilet") continue;
      for (int r : o.rooms) {
        ++toilets;
        bathrooms_with_toilets += scene->rooms()[r].category == "bathroom";
      }
    }
  }
  EXPECT_GT(rooms, 1500);
  EXPECT_GT(typed, rooms / 3);  // rooms with no objects stay untyped
  EXPECT_EQ(bathrooms_with_toilets, toilets);
}

// `forward` goes to the neighbour nearest the view centre, so a neighbour always behind a nearer one
// cannot be walked to. How often that keeps the goal room out of reach of actions on the real data:
// ctest --test-dir build -R ReachableByActions -V prints the counts.
TEST_F(RealDataTest, GoalsAreReachableByActionsFromEveryNdhStart) {
  REQUIRE_DATA();
  int reachable = 0, edges = 0, walkable = 0;
  for (const sim::Episode& ep : episodes()) {
    const sim::Scene& scene = *world().Find(ep.view.scan);
    reachable += std::isfinite(sim::ForwardDistances(scene, ep.goal.end_viewpoints)[ep.view.start_viewpoint]);
  }
  for (const auto& scene : world().scenes()) {
    const sim::WalkableEdges w = sim::CountWalkableEdges(*scene);
    edges += w.edges;
    walkable += w.walkable;
  }
  std::printf("NDH val_seen starts whose goal room actions can reach: %d of %zu\n", reachable, episodes().size());
  std::printf("directed edges forward can take: %d of %d (%.1f%%)\n", walkable, edges, 100.0 * walkable / edges);
  EXPECT_EQ(reachable, static_cast<int>(episodes().size()));
  EXPECT_GT(walkable, edges / 2);
}

TEST_F(RealDataTest, MapsOfARealAndAGeneratedHouseDecode) {
  REQUIRE_DATA();
  const sim::Episode& ep = episodes()[0];
  const sim::Scene& real = *world().Find(ep.view.scan);
  clients::MapOptions options;
  options.start = ep.view.start_viewpoint;
  options.goal_viewpoints = ep.goal.end_viewpoints;
  options.trajectory = ep.goal.player_path;
  options.planner_path = ep.goal.planner_path;
  auto png = clients::RenderMapPng(real, options);
  ASSERT_TRUE(png.ok()) << png.status();
  cv::Mat img = cv::imdecode(std::vector<uchar>(png->begin(), png->end()), cv::IMREAD_COLOR);
  ASSERT_FALSE(img.empty());
  EXPECT_GT(img.cols, 200);
  EXPECT_GT(img.rows, 200);
  // Not blank: rooms are filled.
  EXPECT_LT(cv::mean(img)[0], 250.0);

  auto generated = sim::LoadWorldFromFiles(sim::GenerateWorld({.houses = 3, .seed = 5}).value().files);
  ASSERT_TRUE(generated.ok());
  for (const auto& scene : (*generated)->scenes()) {
    for (int f = 0; f < scene->num_floors(); ++f) {
      auto g = clients::RenderMapPng(*scene, {.floor = f});
      ASSERT_TRUE(g.ok()) << g.status();
      cv::Mat m = cv::imdecode(std::vector<uchar>(g->begin(), g->end()), cv::IMREAD_COLOR);
      ASSERT_FALSE(m.empty());
    }
    EXPECT_EQ(clients::RenderMapPng(*scene, {.floor = 9}).status().code(), absl::StatusCode::kInvalidArgument);
  }
}

// A game that takes the stairs: its map shows each floor it touched, the highest on top, in one PNG.
TEST(MapRenderTest, EveryFloorOfAGameThatTakesTheStairsIsDrawnOneAboveTheOther) {
  auto generated = sim::LoadWorldFromFiles(sim::GenerateWorld({.houses = 8, .seed = 5}).value().files);
  ASSERT_TRUE(generated.ok());
  const sim::Scene* house = nullptr;
  for (const auto& scene : (*generated)->scenes()) {
    if (scene->num_floors() >= 2 && house == nullptr) house = scene.get();
  }
  ASSERT_NE(house, nullptr) << "no house of two floors among 8";
  const int top = house->num_floors() - 1;
  clients::MapOptions options;
  for (int v = 0; v < house->num_viewpoints(); ++v) {
    if (!house->viewpoint(v).included) continue;
    if (house->viewpoint(v).floor == 0 && options.start < 0) options.start = v;
    if (house->viewpoint(v).floor == top) options.goal_viewpoints.push_back(v);
  }
  options.trajectory = {options.start};
  EXPECT_EQ(clients::FloorsOf(*house, options), (std::vector<int>{0, top}));
  auto decode = [](const absl::StatusOr<std::string>& png) {
    return png.ok() ? cv::imdecode(std::vector<uchar>(png->begin(), png->end()), cv::IMREAD_COLOR) : cv::Mat();
  };
  clients::MapOptions one = options;
  one.floor = 0;
  const cv::Mat ground = decode(clients::RenderMapPng(*house, one));
  one.floor = top;
  const cv::Mat upper = decode(clients::RenderMapPng(*house, one));
  const cv::Mat both = decode(clients::RenderFloorsPng(*house, options));
  ASSERT_FALSE(ground.empty() || upper.empty() || both.empty());
  EXPECT_EQ(both.rows, ground.rows + upper.rows);
  EXPECT_EQ(both.cols, std::max(ground.cols, upper.cols));
  // The highest floor on top: the first rows are the upper floor's image.
  EXPECT_EQ(cv::norm(both(cv::Rect(0, 0, upper.cols, upper.rows)), upper, cv::NORM_INF), 0);
  // A map with no start, trajectory or goal is floor 0 alone.
  EXPECT_EQ(clients::FloorsOf(*house, {}), (std::vector<int>{0}));
}

}  // namespace
}  // namespace navchat
