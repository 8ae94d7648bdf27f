// The loopback fixture of the simulator server's end-to-end tests: the built-in sample world served
// twice (split "sample", and split "test" hidden) by a real gRPC server on 127.0.0.1.
#ifndef NAVCHAT_TESTS_SIM_SERVER_FIXTURE_H_
#define NAVCHAT_TESTS_SIM_SERVER_FIXTURE_H_

#include <memory>
#include <string>
#include <vector>

#include "absl/strings/str_cat.h"
#include "sim_client/sim_client.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "server/simulator_service.h"
#include "simulator/sample_world.h"

namespace navchat {

inline constexpr char kNav[] = "navigator-token-1";
inline constexpr char kNav2[] = "navigator-token-2";
inline constexpr char kGuide[] = "guide-token-1";
inline constexpr char kTrustedGuide[] = "trusted-guide-token";
inline constexpr char kEval[] = "evaluator-token-1";
inline constexpr char kAdmin[] = "admin-token-1";
inline constexpr char kOracle[] = "oracle-token-1";

class SimServerTest : public ::testing::Test {
 protected:
  void SetUp() override { Restart({}); }

  void Restart(server::CoreOptions options, server::Server::Options server_options = {}) {
    server_.reset();
    auto world = sim::LoadWorldFromFiles(sim::SampleWorldFiles().world);
    ASSERT_TRUE(world.ok());
    auto eps = sim::ParseEpisodes(sim::SampleWorldFiles().episodes_json, "sample", **world);
    ASSERT_TRUE(eps.ok());
    std::vector<server::SplitEpisodes> splits = {{"sample", *eps}, {"test", *eps}};
    options.hidden_splits = {"test"};
    options.clock = [this] { return now_; };
    goal_ids_.clear();
    for (const sim::Episode& ep : *eps) {
      for (int v : ep.goal.end_viewpoints) goal_ids_.push_back((*world)->Find(ep.view.scan)->viewpoint(v).id);
    }
    auto auth = server::Authenticator::FromSpecs({absl::StrCat("navigator:nav1:", kNav),
                                                  absl::StrCat("navigator:nav2:", kNav2),
                                                  absl::StrCat("guide:guide1:", kGuide),
                                                  absl::StrCat("guide+trusted:house-guide:", kTrustedGuide),
                                                  absl::StrCat("evaluator:eval:", kEval),
                                                  absl::StrCat("guide+oracle:oracle1:", kOracle),
                                                  absl::StrCat("admin:root:", kAdmin)});
    ASSERT_TRUE(auth.ok()) << auth.status();
    auto core = std::make_unique<server::SimulatorCore>(*world, std::move(splits), options);
    if (server_options.game_tokens == nullptr) server_options.game_tokens = game_tokens_;
    auto srv = server::Server::BuildAndStart(server_options, std::move(core), *std::move(auth), signer_);
    ASSERT_TRUE(srv.ok()) << srv.status();
    server_ = *std::move(srv);
    address_ = absl::StrCat("127.0.0.1:", server_->port());
  }
  sim_client::SimClient As(const char* token) { return sim_client::SimClient::Connect(address_, token); }
  // A client that keeps no states: the one-server semantics (limits, NOT_FOUND for what is not here).
  sim_client::SimClient AsPlain(const char* token) { return sim_client::SimClient::Connect(address_, token, false); }

  // One action towards `next` (a neighbour id): forward when it is first in view; else turn (or tilt)
  // so that it becomes first.
  static v1::Action Towards(const v1::Observation& o, const std::string& next) {
    for (int k = 0; k < o.navigable_size(); ++k) {
      const v1::NavigableViewpoint& n = o.navigable(k);
      if (n.viewpoint() != next) continue;
      if (k == 0) return v1::ACTION_FORWARD;
      if (n.rel_heading() > 0.27) return v1::ACTION_RIGHT;
      if (n.rel_heading() < -0.27) return v1::ACTION_LEFT;
      if (n.rel_elevation() > 0.27) return v1::ACTION_UP;
      if (n.rel_elevation() < -0.27) return v1::ACTION_DOWN;
      return n.rel_heading() > 0 ? v1::ACTION_RIGHT : v1::ACTION_LEFT;
    }
    return v1::ACTION_RIGHT;
  }

  // Drives the session to its goal room with the guide's planner view; returns the actions taken.
  int WalkToGoal(sim_client::SimClient& nav, sim_client::SimClient& guide, v1::Observation obs) {
    int actions = 0;
    while (actions < 80) {
      auto plan = guide.PlannerView(obs.session_id());
      EXPECT_TRUE(plan.ok()) << plan.status();
      if (!plan.ok() || plan->path_size() == 1) break;
      auto next = nav.Act(obs.session_id(), Towards(obs, plan->path(1)));
      EXPECT_TRUE(next.ok()) << next.status();
      if (!next.ok()) break;
      obs = *next;
      ++actions;
    }
    return actions;
  }

  server::TokenSigner signer_ = server::TokenSigner::FromKey(std::string(32, 'k')).value();  // --token-key-file
  // --game-token-key-file: null, none (game tokens are refused); Restart serves with what it holds then.
  std::shared_ptr<const server::GameTokenSigner> game_tokens_;
  absl::Time now_ = absl::FromUnixSeconds(1000000);
  std::unique_ptr<server::Server> server_;
  std::string address_;
  std::vector<std::string> goal_ids_;
};

}  // namespace navchat

#endif  // NAVCHAT_TESTS_SIM_SERVER_FIXTURE_H_
