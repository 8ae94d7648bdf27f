#include "simulator/nav_state.h"

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "simulator/test_graphs.h"
#include "simulator/world.h"

namespace navchat::sim {
namespace {

using ::testing::HasSubstr;

class NavStateTest : public ::testing::Test {
 protected:
  void SetUp() override {
    auto data = ParseConnectivity("plus", testing::PlusGraph(), "plus.json");
    ASSERT_TRUE(data.ok());
    auto scene = Scene::Build(*std::move(data));
    ASSERT_TRUE(scene.ok());
    scene_ = *scene;
  }
  NavState At(int vp, double heading) {
    auto s = NavState::Start(scene_.get(), vp, heading);
    EXPECT_TRUE(s.ok()) << s.status();
    return *s;
  }
  std::shared_ptr<const Scene> scene_;
};

TEST_F(NavStateTest, HeadingWrapsBothWays) {
  NavState s = At(0, 0.0);
  ASSERT_TRUE(s.Apply(Action::kLeft).ok());
  EXPECT_EQ(s.heading_step(), 11);
  ASSERT_TRUE(s.Apply(Action::kRight).ok());
  ASSERT_TRUE(s.Apply(Action::kRight).ok());
  EXPECT_EQ(s.heading_step(), 1);
  for (int i = 0; i < 11; ++i) ASSERT_TRUE(s.Apply(Action::kRight).ok());
  EXPECT_EQ(s.heading_step(), 0);
  EXPECT_EQ(s.steps(), 14);
}

TEST_F(NavStateTest, ElevationSaturates) {
  NavState s = At(0, 0.0);
  EXPECT_EQ(s.elevation_level(), 1);
  ASSERT_TRUE(s.Apply(Action::kUp).ok());
  ASSERT_TRUE(s.Apply(Action::kUp).ok());
  ASSERT_TRUE(s.Apply(Action::kUp).ok());
  EXPECT_EQ(s.elevation_level(), 2);
  EXPECT_NEAR(s.elevation(), M_PI / 6, 1e-12);
  EXPECT_EQ(s.view_index(), 24);
  for (int i = 0; i < 4; ++i) ASSERT_TRUE(s.Apply(Action::kDown).ok());
  EXPECT_EQ(s.elevation_level(), 0);
  EXPECT_EQ(s.view_index(), 0);
}

TEST_F(NavStateTest, ForwardTakesTheViewpointNearestTheViewCentre) {
  NavState s = At(0, 0.0);
  ASSERT_TRUE(s.Apply(Action::kForward).ok());
  EXPECT_EQ(scene_->viewpoint(s.viewpoint()).id, "n");
  NavState t = At(0, M_PI / 6);  // 30 deg: ne is nearer the centre than n
  ASSERT_TRUE(t.Apply(Action::kForward).ok());
  EXPECT_EQ(scene_->viewpoint(t.viewpoint()).id, "ne");
  EXPECT_NEAR(t.heading(), M_PI / 6, 1e-12);  // heading kept across moves
}

TEST_F(NavStateTest, ForwardWithNothingInViewIsRefusedAndChangesNothing) {
  NavState s = At(1, 0.0);
  absl::Status st = s.Apply(Action::kForward);
  EXPECT_EQ(st.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(st.message(), HasSubstr("no navigable viewpoint within 40 degrees of heading 0 at viewpoint 'n'"));
  EXPECT_EQ(s.viewpoint(), 1);
  EXPECT_EQ(s.steps(), 0);
}

TEST_F(NavStateTest, StopIsTerminal) {
  NavState s = At(0, 0.0);
  ASSERT_TRUE(s.Apply(Action::kStop).ok());
  EXPECT_TRUE(s.stopped());
  for (Action a : {Action::kLeft, Action::kForward, Action::kStop}) {
    absl::Status st = s.Apply(a);
    EXPECT_EQ(st.code(), absl::StatusCode::kFailedPrecondition);
    EXPECT_THAT(st.message(), HasSubstr("already stopped"));
  }
  EXPECT_EQ(s.steps(), 1);
  EXPECT_EQ(s.viewpoint(), 0);
}

TEST_F(NavStateTest, ForkIsACopyThatDiverges) {
  NavState a = At(0, 0.0);
  NavState b = a;
  ASSERT_TRUE(b.Apply(Action::kForward).ok());
  EXPECT_EQ(a.viewpoint(), 0);
  EXPECT_NE(b.viewpoint(), 0);
}

TEST_F(NavStateTest, StartRejectsExcludedAndUnknownViewpoints) {
  EXPECT_THAT(NavState::Start(scene_.get(), 6, 0).status().message(), HasSubstr("'x' of scan plus is not included"));
  EXPECT_EQ(NavState::Start(scene_.get(), 99, 0).status().code(), absl::StatusCode::kInvalidArgument);
}

TEST(ActionTest, ParseAndName) {
  EXPECT_EQ(*ParseAction("forward"), Action::kForward);
  EXPECT_EQ(*ParseAction("<end>"), Action::kStop);
  EXPECT_EQ(ActionName(Action::kUp), "up");
  EXPECT_THAT(ParseAction("jump").status().message(), HasSubstr("unknown action 'jump'"));
}

}  // namespace
}  // namespace navchat::sim
