#include "simulator/scene.h"

#include <cmath>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "simulator/test_graphs.h"
#include "simulator/world.h"

namespace navchat::sim {
namespace {

using ::testing::ElementsAre;
using ::testing::HasSubstr;

std::shared_ptr<const Scene> Plus() {
  auto data = ParseConnectivity("plus", testing::PlusGraph(), "plus_connectivity.json");
  EXPECT_TRUE(data.ok()) << data.status();
  auto scene = Scene::Build(*std::move(data));
  EXPECT_TRUE(scene.ok()) << scene.status();
  return *scene;
}

TEST(SceneTest, EdgesSkipExcludedViewpoints) {
  auto scene = Plus();
  EXPECT_EQ(scene->num_viewpoints(), 7);
  EXPECT_EQ(scene->num_included(), 6);
  EXPECT_EQ(scene->num_edges(), 6);  // the edge to the excluded x is dropped
  EXPECT_THAT(scene->Neighbors(0), ElementsAre(1, 2, 3, 4, 5));
  EXPECT_FALSE(scene->Adjacent(0, 6));
}

TEST(SceneTest, ShortestPathsAndHops) {
  auto scene = Plus();
  EXPECT_DOUBLE_EQ(scene->Distance(2, 4), 4.0);
  EXPECT_THAT(scene->Path(2, 4), ElementsAre(2, 0, 4));
  EXPECT_EQ(scene->PathNodes(2, 4), 3);
  EXPECT_EQ(scene->NextHop(2, 4), 0);
  EXPECT_EQ(scene->NextHop(2, 2), -1);
  EXPECT_TRUE(std::isinf(scene->Distance(0, 6)));
  EXPECT_EQ(scene->PathNodes(0, 6), 0);
  EXPECT_TRUE(scene->Path(0, 6).empty());
}

TEST(SceneTest, NavigableSortedByAngleWithinFortyDegrees) {
  auto scene = Plus();
  // Looking north (heading 0, elevation 0) from c: n dead ahead, ne at atan(1.5/2.5) = 31 deg.
  auto nav = scene->Navigable(0, ViewIndex(0, 1));
  ASSERT_EQ(nav.size(), 2u);
  EXPECT_EQ(nav[0].viewpoint, 1);
  EXPECT_EQ(nav[1].viewpoint, 5);
  EXPECT_NEAR(nav[1].rel_heading, std::atan2(1.5, 2.5), 1e-6);
  // Heading 30 deg: ne is 1 deg off centre, n 30 deg: ne first.
  nav = scene->Navigable(0, ViewIndex(1, 1));
  ASSERT_EQ(nav.size(), 2u);
  EXPECT_EQ(nav[0].viewpoint, 5);
  // East (heading 90): only e.
  nav = scene->Navigable(0, ViewIndex(3, 1));
  ASSERT_EQ(nav.size(), 1u);
  EXPECT_EQ(nav[0].viewpoint, 2);
  // From n looking north: c is behind, ne 72 deg to the right: nothing in view.
  EXPECT_TRUE(scene->Navigable(1, ViewIndex(0, 1)).empty());
  // Elevation does not change which viewpoints are in view (horizontal test only).
  EXPECT_EQ(scene->Navigable(0, ViewIndex(0, 2)).size(), 2u);
}

TEST(SceneTest, HeadingAndElevationDiscretisation) {
  EXPECT_EQ(HeadingStep(0.0), 0);
  EXPECT_EQ(HeadingStep(2 * M_PI), 0);
  EXPECT_EQ(HeadingStep(-M_PI / 6), 11);
  EXPECT_EQ(HeadingStep(M_PI / 12), 1);          // 15 deg rounds half away from zero
  EXPECT_EQ(HeadingStep(2 * M_PI - 0.01), 0);    // 359.4 deg rounds to 12 -> 0
  EXPECT_EQ(HeadingStep(M_PI), 6);
  EXPECT_EQ(ElevationLevel(0.0), 1);
  EXPECT_EQ(ElevationLevel(-0.3), 0);
  EXPECT_EQ(ElevationLevel(0.3), 2);
  EXPECT_EQ(ViewIndex(3, 2), 27);
}

TEST(SceneTest, AsymmetricGraphIsRejectedNamingBothEnds) {
  auto data = ParseConnectivity(
      "bad", testing::ConnectivityJson({{"a", 0, 0, 0}, {"b", 1, 0, 0}, {"c", 2, 0, 0}}, {{0, 1}}, {1, 2}),
      "bad_connectivity.json");
  ASSERT_TRUE(data.ok());
  auto scene = Scene::Build(*std::move(data));
  ASSERT_FALSE(scene.ok());
  EXPECT_EQ(scene.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(scene.status().message(),
              HasSubstr("bad_connectivity.json: asymmetric graph: [1].unobstructed[2] is true ('b' -> 'c')"));
}

TEST(SceneTest, DuplicateIdIsRejected) {
  auto data = ParseConnectivity("dup", testing::ConnectivityJson({{"a", 0, 0, 0}, {"a", 1, 0, 0}}, {}), "dup.json");
  ASSERT_TRUE(data.ok());
  auto scene = Scene::Build(*std::move(data));
  EXPECT_THAT(scene.status().message(), HasSubstr("dup.json: [1].image_id 'a' repeats element [0]"));
}

}  // namespace
}  // namespace navchat::sim
