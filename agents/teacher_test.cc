#include "agents/teacher.h"

#include "absl/strings/str_cat.h"
#include "gtest/gtest.h"
#include "simulator/episode.h"
#include "simulator/house_gen.h"
#include "simulator/planner.h"

namespace navchat::agents {
namespace {

TEST(TeacherTest, FollowingTheTeacherReachesTheGoalRoomFromEveryGeneratedStart) {
  const sim::GeneratedWorld gen = sim::GenerateWorld({.houses = 8, .seed = 4}).value();
  auto world = sim::LoadWorldFromFiles(gen.files).value();
  int episodes = 0;
  for (const auto& [split, text] : gen.episode_files) {
    const std::vector<sim::Episode> eps = sim::ParseEpisodes(text, split, *world).value();
    for (const sim::Episode& ep : eps) {
      const sim::Scene* scene = world->Find(ep.view.scan);
      const std::vector<double> dist = sim::ForwardDistances(*scene, ep.goal.end_viewpoints);
      EXPECT_TRUE(std::isfinite(dist[ep.view.start_viewpoint])) << ep.view.id << ": goal not reachable by actions";
      if (!std::isfinite(dist[ep.view.start_viewpoint])) continue;
      for (int heading_step = 0; heading_step < 12; heading_step += 5) {
        sim::NavState s = sim::NavState::Start(scene, ep.view.start_viewpoint, heading_step * sim::kAngleStep).value();
        int steps = 0;
        std::string last;
        while (!s.stopped() && steps < 200) {
          const sim::Action a = TeacherAction(s, ep.goal.end_viewpoints);
          if (steps > 180) {
            last += absl::StrCat(sim::ActionName(a), "@", s.viewpoint(), "/h", s.heading_step(), "e", s.elevation_level(), " ");
          }
          ASSERT_TRUE(s.Apply(a).ok());
          ++steps;
        }
        ASSERT_TRUE(s.stopped()) << ep.view.id << ": " << last;
        EXPECT_NE(std::find(ep.goal.end_viewpoints.begin(), ep.goal.end_viewpoints.end(), s.viewpoint()),
                  ep.goal.end_viewpoints.end());
      }
      ++episodes;
    }
  }
  EXPECT_GT(episodes, 20);
}

}  // namespace
}  // namespace navchat::agents
