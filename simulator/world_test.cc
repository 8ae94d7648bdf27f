#include "simulator/world.h"

#include <cmath>
#include <filesystem>
#include <fstream>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "simulator/sample_world.h"
#include "simulator/test_graphs.h"

namespace navchat::sim {
namespace {

using ::testing::HasSubstr;

std::string TempDir(const std::string& name) {
  auto dir = std::filesystem::temp_directory_path() / ("navchat_world_test_" + name);
  std::filesystem::remove_all(dir);
  std::filesystem::create_directories(dir);
  return dir.string();
}

void Write(const std::string& path, const std::string& text) { std::ofstream(path) << text; }

TEST(ParseConnectivityTest, TruncatedJsonNamesFileAndPosition) {
  std::string text = testing::PlusGraph();
  text.resize(text.size() / 2);
  auto data = ParseConnectivity("plus", text, "plus_connectivity.json");
  ASSERT_FALSE(data.ok());
  EXPECT_EQ(data.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(data.status().message(), HasSubstr("plus_connectivity.json: invalid JSON"));
  EXPECT_THAT(data.status().message(), HasSubstr("line 1, column"));
}

TEST(ParseConnectivityTest, WrongFieldTypesNameTheElement) {
  auto check = [](const std::string& from, const std::string& to, const std::string& expected) {
    std::string text = testing::PlusGraph();
    size_t pos = text.find(from);
    ASSERT_NE(pos, std::string::npos) << from;
    text.replace(pos, from.size(), to);
    auto data = ParseConnectivity("plus", text, "p.json");
    ASSERT_FALSE(data.ok()) << from;
    EXPECT_THAT(data.status().message(), HasSubstr(expected));
  };
  check("\"included\":true", "\"included\":\"yes\"", "p.json: [0].included: expected a boolean, got a string");
  check("\"image_id\":\"c\"", "\"image_id\":7", "p.json: [0].image_id: expected a string, got a number");
  check("\"height\":1.5", "\"height\":[1]", "p.json: [0].height: expected a number, got an array");
  check("\"unobstructed\":[false,true", "\"unobstructed\":[0,true", "p.json: [0].unobstructed[0]: expected a boolean");
  check("\"pose\":[1,0,0,0.0", "\"pose\":[1,0,0,\"x\"", "p.json: [0].pose[3]: expected a number");
  check("\"included\":true,", "", "p.json: [0].included: missing");
}

TEST(ParseConnectivityTest, WrongMaskLengthIsReported) {
  std::string text = testing::ConnectivityJson({{"a", 0, 0, 0}, {"b", 1, 0, 0}}, {{0, 1}});
  text.replace(text.find("\"unobstructed\":[false,true]"), 27, "\"unobstructed\":[false]");
  auto data = ParseConnectivity("s", text, "s.json");
  EXPECT_THAT(data.status().message(), HasSubstr("s.json: [0].unobstructed: 1 entries, expected one per viewpoint (2)"));
}

TEST(LoadWorldTest, MissingDirectoryAndFileAreNotFound) {
  auto world = LoadWorld({.connectivity_dir = "/nonexistent/navchat"});
  EXPECT_EQ(world.status().code(), absl::StatusCode::kNotFound);
  EXPECT_THAT(world.status().message(), HasSubstr("/nonexistent/navchat: connectivity directory not found"));
  const std::string dir = TempDir("missing");
  Write(dir + "/plus_connectivity.json", testing::PlusGraph());
  world = LoadWorld({.connectivity_dir = dir, .scans = {"nope"}});
  EXPECT_EQ(world.status().code(), absl::StatusCode::kNotFound);
  EXPECT_THAT(world.status().message(), HasSubstr("nope_connectivity.json: cannot open file"));
  world = LoadWorld({.connectivity_dir = dir, .annotations_dir = dir});
  EXPECT_THAT(world.status().message(), HasSubstr("house_region_to_panorama.json: cannot open file"));
}

TEST(LoadWorldTest, AnnotationsAttachRoomsAndObjects) {
  const std::string dir = TempDir("annotated");
  Write(dir + "/plus_connectivity.json", testing::PlusGraph());
  Write(dir + "/house_region_to_panorama.json", R"({"plus": {"0": ["c", "n"], "3": ["e"]}, "other": {}})");
  Write(dir + "/house_obj_regions.json", R"({"plus": {"plant": ["3", "0"]}})");
  auto world = LoadWorld({.connectivity_dir = dir, .annotations_dir = dir});
  ASSERT_TRUE(world.ok()) << world.status();
  const Scene* scene = (*world)->Find("plus");
  ASSERT_NE(scene, nullptr);
  ASSERT_EQ(scene->rooms().size(), 2u);
  EXPECT_EQ(scene->viewpoint(*scene->Find("n")).room, 0);
  EXPECT_EQ(scene->viewpoint(*scene->Find("e")).room, 1);
  ASSERT_NE(scene->FindObject("plant"), nullptr);
  EXPECT_EQ(scene->FindObject("plant")->rooms, (std::vector<int>{1, 0}));

  Write(dir + "/house_region_to_panorama.json", R"({"plus": {"0": ["c", "zz"]}})");
  world = LoadWorld({.connectivity_dir = dir, .annotations_dir = dir});
  EXPECT_THAT(world.status().message(),
              HasSubstr("house_region_to_panorama.json: [\"plus\"][\"0\"][1]: unknown viewpoint 'zz' in scan plus"));
  Write(dir + "/house_region_to_panorama.json", R"({"plus": {"0": ["c"]}})");
  world = LoadWorld({.connectivity_dir = dir, .annotations_dir = dir});
  EXPECT_THAT(world.status().message(), HasSubstr("house_obj_regions.json: [\"plus\"][\"plant\"][0]: unknown region '3'"));
}

TEST(SampleWorldTest, LoadsThroughTheRealLoaderAndWritesTheSameFiles) {
  auto world = LoadWorldFromFiles(SampleWorldFiles().world);
  ASSERT_TRUE(world.ok()) << world.status();
  ASSERT_EQ((*world)->scenes().size(), 2u);
  const Scene* duplex = (*world)->Find("sampleDuplex2");
  ASSERT_NE(duplex, nullptr);
  EXPECT_EQ(duplex->num_floors(), 2);
  EXPECT_FALSE((*world)->TargetTuples("sampleFlat01").empty());
  for (const auto& scene : (*world)->scenes()) {
    for (int i = 0; i < scene->num_viewpoints(); ++i) {
      EXPECT_TRUE(std::isfinite(scene->Distance(0, i))) << scene->scan() << " not connected";
    }
  }
  const std::string dir = TempDir("sample");
  ASSERT_TRUE(WriteSampleWorld(dir).ok());
  auto loaded = LoadWorld({.connectivity_dir = dir + "/matterport/connectivity", .annotations_dir = dir + "/cvdn"});
  ASSERT_TRUE(loaded.ok()) << loaded.status();
  EXPECT_EQ((*loaded)->scenes().size(), 2u);
  EXPECT_EQ((*loaded)->Find("sampleFlat01")->num_edges(), (*world)->Find("sampleFlat01")->num_edges());
}

}  // namespace
}  // namespace navchat::sim
