// The generated world: connectivity, solvable games, determinism, the loader round trip, object
// affinities, semantic features and the feature TSV.
#include <filesystem>
#include <fstream>
#include <map>
#include <queue>

#include <unistd.h>

#include "absl/strings/str_cat.h"
#include "gmock/gmock.h"
#include "nlohmann/json.hpp"
#include "gtest/gtest.h"
#include "simulator/catalogue.h"
#include "simulator/episode.h"
#include "simulator/episode_gen.h"
#include "simulator/features.h"
#include "simulator/house_gen.h"
#include "simulator/json_util.h"
#include "simulator/planner.h"
#include "simulator/scripted.h"
#include "simulator/test_graphs.h"

namespace navchat::sim {
namespace {

namespace fs = std::filesystem;
using ::testing::HasSubstr;

const GeneratedWorld& Default() {
  static const GeneratedWorld* world = new GeneratedWorld(GenerateWorld({}).value());
  return *world;
}
std::shared_ptr<const World> Loaded() {
  static std::shared_ptr<const World> world = LoadWorldFromFiles(Default().files).value();
  return world;
}

// Viewpoints reachable from `from` using only edges that `keep` accepts.
int Reach(const Scene& s, int from, const std::function<bool(int, int)>& keep) {
  std::vector<bool> seen(s.num_viewpoints());
  std::queue<int> q;
  q.push(from);
  seen[from] = true;
  int n = 0;
  while (!q.empty()) {
    const int v = q.front();
    q.pop();
    ++n;
    for (int u : s.Neighbors(v)) {
      if (!seen[u] && keep(v, u)) seen[u] = true, q.push(u);
    }
  }
  return n;
}

TEST(WorldGenTest, EveryHouseIsConnectedWithinEachFloorAndAcrossItsStairs) {
  ASSERT_EQ(Loaded()->scenes().size(), 40u);
  int multi_floor = 0;
  for (const auto& scene : Loaded()->scenes()) {
    ASSERT_EQ(Reach(*scene, 0, [](int, int) { return true; }), scene->num_included()) << scene->scan();
    multi_floor += scene->num_floors() > 1;
    for (int f = 0; f < scene->num_floors(); ++f) {
      int first = -1, on_floor = 0;
      for (int v = 0; v < scene->num_viewpoints(); ++v) {
        if (scene->viewpoint(v).floor == f) on_floor++, first = first < 0 ? v : first;
      }
      ASSERT_GT(on_floor, 0) << scene->scan() << " floor " << f;
      EXPECT_EQ(Reach(*scene, first, [&](int a, int b) { return scene->viewpoint(a).floor == f && scene->viewpoint(b).floor == f; }),
                on_floor)
          << scene->scan() << " floor " << f;
    }
  }
  EXPECT_GT(multi_floor, 10);
  EXPECT_LT(multi_floor, 35);
}

TEST(WorldGenTest, EveryGameIsSolvableWithinTheRecipesBounds) {
  int games = 0;
  for (const auto& [split, text] : Default().episode_files) {
    auto eps = ParseEpisodes(text, split, *Loaded());
    ASSERT_TRUE(eps.ok()) << eps.status();
    for (const Episode& ep : *eps) {
      const Scene& scene = *Loaded()->Find(ep.view.scan);
      ASSERT_FALSE(ep.goal.end_viewpoints.empty());
      int nearest = 1 << 30;
      for (int e : ep.goal.end_viewpoints) {
        ASSERT_GT(scene.PathNodes(ep.view.start_viewpoint, e), 0);
        nearest = std::min(nearest, scene.PathNodes(ep.view.start_viewpoint, e));
        EXPECT_NE(e, ep.view.start_viewpoint);
      }
      EXPECT_TRUE(std::isfinite(ForwardDistances(scene, ep.goal.end_viewpoints)[ep.view.start_viewpoint])) << ep.view.id;
      EXPECT_GE(nearest, 4) << ep.view.id;
      EXPECT_LE(nearest, 35) << ep.view.id;
      // The target is in the goal room and in at least one other.
      const int goal_room = scene.viewpoint(ep.goal.end_viewpoints[0]).room;
      bool found = false;
      for (const ObjectPlacement& o : scene.objects()) {
        if (o.category == ep.view.target) {
          found = std::find(o.rooms.begin(), o.rooms.end(), goal_room) != o.rooms.end();
          EXPECT_GE(o.rooms.size(), 2u);
        }
      }
      EXPECT_TRUE(found) << ep.view.id;
      EXPECT_FALSE(ep.goal.reference_dialog.empty());
      ++games;
    }
  }
  EXPECT_GT(games, 300);
}

// As on the real houses (RealDataTest.GoalsAreReachableByActionsFromEveryNdhStart: 97.0 %), most edges
// are one `forward` can take; ctest -R ForwardCanTake -V prints the share.
TEST(WorldGenTest, MostEdgesAreOnesForwardCanTake) {
  int edges = 0, walkable = 0;
  for (const auto& scene : Loaded()->scenes()) {
    const WalkableEdges w = CountWalkableEdges(*scene);
    edges += w.edges;
    walkable += w.walkable;
  }
  std::printf("directed edges forward can take: %d of %d (%.1f%%)\n", walkable, edges, 100.0 * walkable / edges);
  EXPECT_GT(walkable, edges * 9 / 10);
}

TEST(WorldGenTest, SplitsAreByHouse) {
  const nlohmann::json doc = nlohmann::json::parse(Default().splits);
  std::map<std::string, std::string> split_of_scan;
  for (const char* split : {"train", "val_unseen", "test"}) {
    for (const auto& scan : doc[split]) split_of_scan[scan.get<std::string>()] = split;
  }
  EXPECT_EQ(split_of_scan.size(), 40u);
  for (const auto& [split, text] : Default().episode_files) {
    auto eps = ParseEpisodes(text, split, *Loaded()).value();
    EXPECT_FALSE(eps.empty()) << split;
    for (const Episode& ep : eps) {
      EXPECT_EQ(split_of_scan[ep.view.scan], split == "val_seen" ? "train" : split) << ep.view.id;
    }
  }
}

TEST(WorldGenTest, OneSeedGivesByteIdenticalFilesAndAnotherSeedOthers) {
  const GeneratedWorld again = GenerateWorld({}).value();
  ASSERT_EQ(again.files.connectivity.size(), Default().files.connectivity.size());
  for (size_t k = 0; k < again.files.connectivity.size(); ++k) {
    EXPECT_EQ(again.files.connectivity[k], Default().files.connectivity[k]);
  }
  EXPECT_EQ(again.files.region_to_panorama, Default().files.region_to_panorama);
  EXPECT_EQ(again.files.obj_regions, Default().files.obj_regions);
  EXPECT_EQ(again.files.region_categories, Default().files.region_categories);
  EXPECT_EQ(again.files.target_tuples, Default().files.target_tuples);
  EXPECT_EQ(again.episode_files, Default().episode_files);
  const GeneratedWorld other = GenerateWorld({.houses = 40, .seed = 2}).value();
  EXPECT_NE(other.files.connectivity[0], Default().files.connectivity[0]);
}

TEST(WorldGenTest, AGeneratedDirectoryRoundTripsThroughTheRealDataLoader) {
  const fs::path dir = fs::temp_directory_path() / absl::StrCat("navchat-world-", ::getpid());
  ASSERT_TRUE(WriteGeneratedWorld(Default(), dir.string()).ok());
  auto world = LoadWorld({.connectivity_dir = (dir / "matterport/connectivity").string(),
                          .annotations_dir = (dir / "cvdn").string()});
  ASSERT_TRUE(world.ok()) << world.status();
  ASSERT_EQ((*world)->scenes().size(), Loaded()->scenes().size());
  for (size_t k = 0; k < Loaded()->scenes().size(); ++k) {
    const Scene &a = *(*world)->scenes()[k], &b = *Loaded()->scenes()[k];
    EXPECT_EQ(a.scan(), b.scan());
    EXPECT_EQ(a.num_edges(), b.num_edges());
    EXPECT_EQ(a.num_floors(), b.num_floors());
    ASSERT_EQ(a.rooms().size(), b.rooms().size());
    for (size_t r = 0; r < a.rooms().size(); ++r) {
      EXPECT_EQ(a.rooms()[r].category, b.rooms()[r].category);
      EXPECT_FALSE(a.rooms()[r].category_inferred);
    }
    EXPECT_EQ((*world)->TargetTuples(a.scan()).size(), Loaded()->TargetTuples(b.scan()).size());
  }
  for (const char* split : {"train", "val_seen", "val_unseen", "test"}) {
    auto eps = LoadEpisodes((dir / "cvdn" / absl::StrCat(split, ".json")).string(), **world);
    EXPECT_TRUE(eps.ok()) << eps.status();
  }
  fs::remove_all(dir);
}

TEST(WorldGenTest, ObjectsFollowTheirRoomAffinities) {
  int toilets = 0, beds = 0;
  for (const GenHouse& h : Default().houses) {
    for (const GenRoom& room : h.rooms) {
      EXPECT_FALSE(room.objects.empty());
      EXPECT_FALSE(room.viewpoints.empty());
      for (int o : room.objects) {
        const std::string name = Objects()[o].name;
        if (name == "toilet") {
          ++toilets;
          EXPECT_EQ(room.type, RoomType::kBathroom);
        }
        if (name == "stove") EXPECT_EQ(room.type, RoomType::kKitchen);
        if (name == "bed") {
          ++beds;
          EXPECT_TRUE(room.type == RoomType::kBedroom || room.type == RoomType::kOffice);
        }
      }
    }
  }
  EXPECT_GT(toilets, 20);
  EXPECT_GT(beds, 20);
  // Every CVDN target category has a home.
  for (int o = 0; o < kNumCvdnTargets; ++o) {
    float best = 0;
    for (float a : Objects()[o].affinity) best = std::max(best, a);
    EXPECT_GT(best, 0.09f) << Objects()[o].name;
  }
}

TEST(FeaturesTest, SemanticFeaturesAreDeterministicAndSeeDoorsStairsAndRooms) {
  const SemanticLayout& L = Semantic();
  EXPECT_EQ(L.size, static_cast<int>(Objects().size()) + 2 * kNumRoomTypes + 2 + 1 + 2 + 4);
  auto again = LoadWorldFromFiles(GenerateWorld({}).value().files).value();
  int doors = 0, stairs_up = 0;
  for (size_t k = 0; k < 5; ++k) {
    const Scene& scene = *Loaded()->scenes()[k];
    const std::vector<float> f = SemanticFeatures(scene);
    ASSERT_EQ(f, SemanticFeatures(*again->scenes()[k]));
    ASSERT_EQ(f.size(), static_cast<size_t>(scene.num_viewpoints()) * kNumViews * L.size);
    for (int v = 0; v < scene.num_viewpoints(); ++v) {
      for (int view = 0; view < kNumViews; ++view) {
        const float* x = f.data() + (static_cast<size_t>(v) * kNumViews + view) * L.size;
        const auto nav = scene.Navigable(v, view);
        bool other_room = false, up = false;
        for (const NavigableEntry& e : nav) {
          other_room |= scene.viewpoint(e.viewpoint).room != scene.viewpoint(v).room;
          up |= scene.viewpoint(e.viewpoint).position.z() > scene.viewpoint(v).position.z() + 1;
        }
        EXPECT_EQ(x[L.door] > 0, other_room);
        EXPECT_EQ(x[L.stairs] > 0, up);
        EXPECT_EQ(x[L.navigable] > 0, !nav.empty());
        doors += other_room;
        stairs_up += up;
        const int type = RoomTypeIndex(scene.rooms()[scene.viewpoint(v).room].category);
        EXPECT_EQ(x[L.current_room + type], 1.0f);
        EXPECT_NEAR(x[L.angles + 1], std::cos((view % kHeadingSteps) * kAngleStep), 1e-6);
        for (int d = 0; d < L.size; ++d) EXPECT_TRUE(x[d] >= -1.0f && x[d] <= 1.0f);
      }
    }
  }
  EXPECT_GT(doors, 0);
  EXPECT_GT(stairs_up, 0);
  // Through the store, the same numbers.
  auto store = FeatureStore::Semantic(Loaded());
  const Scene& scene = *Loaded()->scenes()[0];
  auto row = store->Get(scene.scan(), scene.viewpoint(3).id);
  ASSERT_TRUE(row.ok());
  const std::vector<float> all = SemanticFeatures(scene);
  EXPECT_TRUE(std::equal(row->begin(), row->end(), all.begin() + 3 * kNumViews * L.size));
  EXPECT_EQ(store->Get(scene.scan(), "nope").status().code(), absl::StatusCode::kNotFound);
}

TEST(FeaturesTest, TheTsvReaderReadsWhatTheWriterWroteAndNamesBadLines) {
  const fs::path dir = fs::temp_directory_path() / absl::StrCat("navchat-tsv-", ::getpid());
  fs::create_directories(dir);
  std::vector<std::tuple<std::string, std::string, std::vector<float>>> rows;
  for (int k = 0; k < 3; ++k) {
    std::vector<float> values(kNumViews * 8);
    for (size_t i = 0; i < values.size(); ++i) values[i] = 0.25f * k + 0.001f * i;
    rows.emplace_back("scanA", absl::StrCat("vp", k), values);
  }
  const std::string path = (dir / "feat.tsv").string();
  ASSERT_TRUE(WriteFeatureTsv(path, rows).ok());
  auto store = FeatureStore::ReadTsv(path);
  ASSERT_TRUE(store.ok()) << store.status();
  EXPECT_EQ((*store)->dim(), 8);
  auto got = (*store)->Get("scanA", "vp2");
  ASSERT_TRUE(got.ok());
  EXPECT_TRUE(std::equal(got->begin(), got->end(), std::get<2>(rows[2]).begin()));
  EXPECT_EQ((*store)->Get("scanA", "vp9").status().code(), absl::StatusCode::kNotFound);
  {
    std::ofstream bad(dir / "bad.tsv");
    bad << "scanA\tvp0\t640\t480\t60\t" << "AAAA" << "\n";
  }
  auto st = FeatureStore::ReadTsv((dir / "bad.tsv").string()).status();
  EXPECT_EQ(st.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(st.message(), HasSubstr("bad.tsv:1: features: 3 bytes"));
  {
    std::ofstream bad(dir / "fields.tsv");
    bad << "scanA\tvp0\t640\n";
  }
  EXPECT_THAT(FeatureStore::ReadTsv((dir / "fields.tsv").string()).status().message(), HasSubstr("fields.tsv:1: 3 fields"));
  fs::remove_all(dir);
}

TEST(ScriptedTest, TheGuideDescribesThePathAndAnswersTheQuestion) {
  const Scene& scene = *Loaded()->scenes()[0];
  const std::vector<TargetTuple>& tuples = Loaded()->TargetTuples(scene.scan());
  ASSERT_FALSE(tuples.empty());
  const TargetTuple& t = tuples[0];
  ScriptedGuide guide(7);
  const std::vector<int> path = PlannerPath(scene, t.start_viewpoint, t.end_viewpoints);
  const std::string a = guide.Answer(scene, t.start_viewpoint, 0.0, path, t.target, t.end_viewpoints, "where should I go now?");
  EXPECT_FALSE(a.empty());
  EXPECT_EQ(a, guide.Answer(scene, t.start_viewpoint, 0.0, path, t.target, t.end_viewpoints, "where should I go now?"));
  EXPECT_EQ(a.back(), '.');
  const std::string in_goal = guide.Answer(scene, t.end_viewpoints[0], 0.0, {&t.end_viewpoints[0], 1}, t.target,
                                           t.end_viewpoints, "is it here?");
  EXPECT_THAT(in_goal, HasSubstr(ObjectWords(t.target)));
  const std::string lr = guide.Answer(scene, t.start_viewpoint, 0.0, path, t.target, t.end_viewpoints, "should I go left or right?");
  EXPECT_THAT(lr, ::testing::AnyOf(::testing::StartsWith("Left"), ::testing::StartsWith("Right"),
                                   ::testing::StartsWith("Neither"), ::testing::StartsWith("Behind")));
  ScriptedQuestioner questioner(7);
  const std::string q = questioner.Ask(scene, t.start_viewpoint, 0, t.target, 0);
  EXPECT_EQ(q.back(), '?');
}

}  // namespace
}  // namespace navchat::sim

namespace navchat::sim {
namespace {

// world script's core: a set-up whose goal room no action reaches is dropped, naming it; the others play.
TEST(ScriptGamesTest, AnUnreachableSetUpIsDroppedWithItsReasonAndTheRestArePlayed) {
  WorldFiles files;
  // The plus graph's centre and arms, and `iso`, a viewpoint with no edge at all.
  files.connectivity = {{"t1", testing::ConnectivityJson({{"c", 0, 0, 1.5}, {"n", 0, 2, 1.5}, {"e", 2, 0, 1.5},
                                                          {"s", 0, -2, 1.5}, {"w", -2, 0, 1.5}, {"iso", 8, 8, 1.5}},
                                                         {{0, 1}, {0, 2}, {0, 3}, {0, 4}})}};
  files.region_to_panorama = R"({"t1": {"0": ["c", "e", "s", "w"], "1": ["iso"], "2": ["n"]}})";
  files.obj_regions = R"({"t1": {"plant": ["1", "2"]}})";
  files.target_tuples = R"({"t1": [["plant", "c", "1", ["iso"], [1]], ["plant", "s", "2", ["n"], [3]]]})";
  auto world = LoadWorldFromFiles(files);
  ASSERT_TRUE(world.ok()) << world.status();
  auto games = ScriptGames(**world, {{"t1", "val_unseen"}}, {.seed = 3, .games_per_setup = 2});
  ASSERT_TRUE(games.ok()) << games.status();
  EXPECT_EQ(games->setups, 2);
  ASSERT_EQ(games->dropped.size(), 1u);
  EXPECT_THAT(games->dropped[0], ::testing::HasSubstr("scan t1 set-up 0 (plant)"));
  EXPECT_THAT(games->dropped[0], ::testing::HasSubstr("cannot be reached with actions"));
  EXPECT_EQ(games->games["val_unseen"], 2);  // two variants of the reachable set-up
  EXPECT_EQ(games->games["train"], 0);
  EXPECT_EQ(ScriptGames(**world, {}, {.games_per_setup = 0}).status().code(), absl::StatusCode::kInvalidArgument);
  auto none = ScriptGames(**world, {}, {});  // a house with no split plays nothing
  ASSERT_TRUE(none.ok());
  EXPECT_EQ(none->houses_without_split, 1);
}

}  // namespace
}  // namespace navchat::sim
