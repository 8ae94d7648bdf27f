// Registry agents as in-process ports: whole games on the game engine with no agent server; the one
// rollout loop's edge cases (no reachable goal, sampling, a kept state, LibTorch errors).
#include "agents/local_agents.h"

#include <atomic>
#include <cmath>
#include <filesystem>
#include <iostream>
#include <set>
#include <thread>

#include <unistd.h>

#include "absl/strings/str_cat.h"
#include "agents/history_cache.h"
#include "agents/rollout.h"
#include "agents/step_batcher.h"
#include "agents/training.h"
#include "engine/executor.h"
#include "engine/game.h"
#include "engine/local_simulator.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "simulator/house_gen.h"

namespace navchat::agents {
namespace {

using ::testing::HasSubstr;

struct World {
  sim::GeneratedWorld gen = sim::GenerateWorld({.houses = 4, .seed = 31}).value();
  std::shared_ptr<const sim::World> world = sim::LoadWorldFromFiles(gen.files).value();
  std::shared_ptr<const sim::FeatureStore> features = sim::FeatureStore::Semantic(world);
  std::vector<sim::Episode> episodes = sim::GeneratedEpisodes(gen, *world).value();
  std::string dir = std::filesystem::temp_directory_path() / absl::StrCat("navchat-local-", ::getpid());
  World() {
    episodes.resize(std::min<size_t>(episodes.size(), 6));
    const Vocab vocab = BuildVocab(episodes, 1);
    ModelSizes sizes;
    sizes.vocab = vocab.size();
    sizes.feature = features->dim();
    torch::manual_seed(3);
    Navigator nav(sizes);
    EXPECT_TRUE(SaveCheckpoint(dir + "/nav", *nav, nullptr, vocab, {"navigator", sizes, "semantic", "all", "", 3, 0, ""}).ok());
    // The same weights, trained per exchange as far as the manifest says.
    EXPECT_TRUE(SaveCheckpoint(dir + "/nav-exchange", *nav, nullptr, vocab,
                               {"navigator", sizes, "semantic", "all", "", 3, 0, "", "exchange", ""})
                    .ok());
    // The same weights that never stop: its games run to their last action (every question an RMM step).
    {
      torch::NoGradGuard no_grad;
      nav->decoder_out->bias[kNavActions - 1].fill_(-1e4);
    }
    EXPECT_TRUE(SaveCheckpoint(dir + "/nav-go", *nav, nullptr, vocab, {"navigator", sizes, "semantic", "all", "", 3, 0, ""}).ok());
    // One that reads the target cue, heavily (the cue's input weights scaled up): a clone that lost the
    // cue acts otherwise.
    ModelSizes cue = sizes;
    cue.target_cue = true;
    Navigator cued(cue);
    {
      torch::NoGradGuard no_grad;
      cued->decoder_out->bias[kNavActions - 1].fill_(-1e4);
      cued->decoder->weight_ih.narrow(1, NavigatorInputWidth(cue) + cue.action_embedding - kTargetCue, kTargetCue).mul_(50);
    }
    EXPECT_TRUE(SaveCheckpoint(dir + "/nav-go-cue", *cued, nullptr, vocab, {"navigator", cue, "semantic", "all", "", 3, 0, ""}).ok());
  }
  ~World() { std::filesystem::remove_all(dir); }
  std::shared_ptr<server::SimulatorCore> Core() const {
    return std::make_shared<server::SimulatorCore>(world, std::vector<server::SplitEpisodes>{{"train", episodes}},
                                                   server::CoreOptions{});
  }
  v1::Episode Episode(int k) const {
    v1::Episode ep;
    ep.set_episode_id(episodes[k].view.id);
    ep.set_scan(episodes[k].view.scan);
    ep.set_target(episodes[k].view.target);
    return ep;
  }
};
const World& W() {
  static World* w = new World();
  return *w;
}

struct InProcess {
  std::shared_ptr<server::SimulatorCore> core = W().Core();
  engine::LocalSimulator sim{core, {"admin", server::Role::kAdmin}};
  LocalNavigator navigator;
  LocalGuide guide;
  engine::Executor executor{8};
  engine::GameEngine engine{{&sim, &navigator, &guide, "guide"}, &executor};
  explicit InProcess(const std::string& policy)
      : navigator(W().world, MakeNavigator(policy, W().features).value(), MakeSpeaker("scripted", W().features).value(),
                  &sim, &sim, AgentInfoFor("navigator", policy, "scripted")),
        guide(W().world, MakeSpeaker("scripted", W().features).value(), &sim, AgentInfoFor("guide", "scripted")) {}
};

TEST(LocalAgentsTest, TheTeacherWinsWholeGamesInProcess) {
  InProcess p("teacher");
  for (int k = 0; k < 3; ++k) {
    v1::GameOptions o;
    auto r = p.engine.Play(W().Episode(k), o, &p.sim);
    ASSERT_TRUE(r.ok()) << r.status();
    EXPECT_EQ(r->end_reason(), "stopped");
    EXPECT_TRUE(r->score().success()) << W().Episode(k).episode_id();
    EXPECT_GT(r->exchanges_size(), 0);
    EXPECT_EQ(r->agents().navigator().policy(), "teacher");
  }
  EXPECT_EQ(p.core->num_sessions(), 0);
}

// The random baseline walks each game its own way (it once replayed one walk in every game: every game
// stopped after the same number of actions), and the same way whatever order the games come in.
TEST(LocalAgentsTest, TheRandomNavigatorWalksEachGameItsOwnWayAndTheSameWayInAnyOrder) {
  InProcess forward("random"), backward("random");
  const int n = static_cast<int>(W().episodes.size());
  std::vector<std::vector<int>> walks(n), again(n);
  auto play = [](InProcess& p, const v1::Episode& episode, std::vector<int>& walk) {
    auto r = p.engine.Play(episode, v1::GameOptions(), &p.sim);
    ASSERT_TRUE(r.ok()) << r.status();
    for (const int a : r->actions()) walk.push_back(a);
  };
  for (int k = 0; k < n; ++k) play(forward, W().Episode(k), walks[k]);
  for (int k = n - 1; k >= 0; --k) play(backward, W().Episode(k), again[k]);
  std::set<size_t> lengths;
  for (int k = 0; k < n; ++k) {
    EXPECT_EQ(walks[k], again[k]) << W().Episode(k).episode_id() << ": the same game, the same walk";
    lengths.insert(walks[k].size());
  }
  EXPECT_GE(lengths.size(), 4u) << "games of " << n << " with their own numbers of actions";
}

TEST(LocalAgentsTest, ALearnedNavigatorPlaysRmmWithSampledRolloutsReproducibly) {
  const std::string policy = "learned:" + W().dir + "/nav";
  v1::GameOptions o;
  o.set_branches(2);
  o.set_max_actions(12);
  o.set_seed(4);
  InProcess a(policy), b(policy);
  auto ra = a.engine.Play(W().Episode(0), o, &a.sim);
  auto rb = b.engine.Play(W().Episode(0), o, &b.sim);
  ASSERT_TRUE(ra.ok()) << ra.status();
  ASSERT_TRUE(rb.ok()) << rb.status();
  ASSERT_GT(ra->branch_choices_size(), 0);
  bool sampled_differs = false;
  for (int c = 0; c < ra->branch_choices_size(); ++c) {
    const v1::BranchChoice& x = ra->branch_choices(c);
    EXPECT_EQ(x.chosen(), rb->branch_choices(c).chosen());
    for (int i = 0; i < x.branches_size(); ++i) {
      EXPECT_EQ(x.branches(i).actions_size(), rb->branch_choices(c).branches(i).actions_size());
      // Rollout 1 of a pair samples; rollout 0 is the argmax.
      if (x.branches(i).rollout_index() == 1) {
        const v1::Branch& argmax = x.branches(i - 1);
        for (int k = 0; k < std::min(argmax.actions_size(), x.branches(i).actions_size()); ++k) {
          sampled_differs |= argmax.actions(k) != x.branches(i).actions(k);
        }
      }
    }
  }
  EXPECT_TRUE(sampled_differs) << "an untrained policy's samples should leave its argmax somewhere";
  EXPECT_EQ(ra->actions_size(), rb->actions_size());
}

// A navigator port without RolloutBatch: the engine sends each of a step's rollouts as its own call, as
// it did before issue #28 (and does for people and for agents that lack it).
class OneByOne final : public engine::NavigatorPort {
 public:
  explicit OneByOne(engine::NavigatorPort* inner) : inner_(inner) {}
  absl::StatusOr<v1::AgentInfo> Describe() override { return inner_->Describe(); }
  absl::StatusOr<std::vector<engine::Utterance>> Ask(const engine::AskRequest& r) override { return inner_->Ask(r); }
  absl::StatusOr<engine::RolloutResult> Rollout(const engine::RolloutRequest& r) override { return inner_->Rollout(r); }

 private:
  engine::NavigatorPort* inner_;
};

// A Prometheus counter of an agent's MetricsText.
double Counter(const std::string& metrics, const std::string& name) {
  const size_t at = metrics.find("\n" + name + " ");
  return at == std::string::npos ? -1 : std::stod(metrics.substr(at + name.size() + 2));
}

// Issue #28: an RMM step's 27 rollouts as one RolloutBatch play the same games as 27 Rollout calls
// (the same records, log-probabilities to float rounding), and the navigator encodes the step's nine
// distinct histories as one batch.
TEST(LocalAgentsTest, RmmGamesPlayTheSameWithARolloutBatchAsWithOneRolloutACall) {
  const std::string spec = "learned:" + W().dir + "/nav-go";
  v1::GameOptions o;
  o.set_branches(3);
  o.set_max_actions(16);
  o.set_seed(7);
  struct Side {
    std::shared_ptr<server::SimulatorCore> core = W().Core();
    engine::LocalSimulator sim{core, {"admin", server::Role::kAdmin}};
    std::unique_ptr<NavigatorAgent> agent;
    NavigatorAgent* raw = nullptr;
    std::unique_ptr<LocalNavigator> navigator;
    LocalGuide guide{W().world, MakeSpeaker("scripted", W().features).value(), &sim, AgentInfoFor("guide", "scripted")};
    engine::Executor executor{8};
  };
  auto make = [&](Side& side) {
    side.agent = MakeNavigator(spec, W().features, 1, 32, 64).value();
    side.raw = side.agent.get();
    side.navigator = std::make_unique<LocalNavigator>(W().world, std::move(side.agent), MakeSpeaker("scripted", W().features).value(),
                                                      &side.sim, &side.sim, AgentInfoFor("navigator", spec, "scripted"));
  };
  Side batched, single;
  make(batched);
  make(single);
  OneByOne one_by_one(single.navigator.get());
  engine::GameEngine batch_engine({&batched.sim, batched.navigator.get(), &batched.guide, "guide"}, &batched.executor);
  engine::GameEngine single_engine({&single.sim, &one_by_one, &single.guide, "guide"}, &single.executor);
  int steps = 0;
  for (int k = 0; k < 3; ++k) {
    auto a = batch_engine.Play(W().Episode(k), o, &batched.sim);
    auto b = single_engine.Play(W().Episode(k), o, &single.sim);
    ASSERT_TRUE(a.ok()) << a.status();
    ASSERT_TRUE(b.ok()) << b.status();
    EXPECT_EQ(std::vector<int>(a->actions().begin(), a->actions().end()), std::vector<int>(b->actions().begin(), b->actions().end()));
    EXPECT_EQ(a->end_reason(), b->end_reason());
    EXPECT_EQ(a->calls(), b->calls()) << "a batch counts as its rollouts";
    EXPECT_DOUBLE_EQ(a->score().goal_progress(), b->score().goal_progress());
    ASSERT_EQ(a->exchanges_size(), b->exchanges_size());
    for (int e = 0; e < a->exchanges_size(); ++e) EXPECT_EQ(a->exchanges(e).DebugString(), b->exchanges(e).DebugString());
    ASSERT_EQ(a->branch_choices_size(), b->branch_choices_size());
    ASSERT_GT(a->branch_choices_size(), 0);
    for (int c = 0; c < a->branch_choices_size(); ++c) {
      const v1::BranchChoice &x = a->branch_choices(c), &y = b->branch_choices(c);
      ++steps;
      EXPECT_EQ(x.chosen(), y.chosen());
      EXPECT_EQ(x.adopted_actions(), y.adopted_actions());
      EXPECT_EQ(x.concurrent(), 27) << "the batch's rollouts are all in flight at once";
      ASSERT_EQ(x.branches_size(), 27);
      ASSERT_EQ(y.branches_size(), 27);
      for (int i = 0; i < 27; ++i) {
        EXPECT_EQ(std::vector<int>(x.branches(i).actions().begin(), x.branches(i).actions().end()),
                  std::vector<int>(y.branches(i).actions().begin(), y.branches(i).actions().end()));
        EXPECT_NEAR(x.branches(i).value(), y.branches(i).value(), 1e-4);
        EXPECT_EQ(x.branches(i).question(), y.branches(i).question());
        EXPECT_EQ(x.branches(i).answer(), y.branches(i).answer());
      }
    }
  }
  EXPECT_EQ(steps, 3 * 4) << "16 actions, a question every 4";
  EXPECT_EQ(batched.core->num_sessions(), 0);
  // Nine distinct histories a step, each in two pieces (dialogue, target) of one batch each; the games'
  // first encodings (before any branch) are few.
  const std::string m = batched.raw->MetricsText();
  const double rows = Counter(m, "navchat_encode_rows_total"), batches = Counter(m, "navchat_encode_batches_total");
  ASSERT_GT(batches, 0) << m;
  EXPECT_GE(rows / batches, 8.0) << batched.raw->Usage();
  EXPECT_LE(batches, 2 * steps + 6) << batched.raw->Usage();
  std::cout << "batched: " << batched.raw->Usage() << "\none by one: " << single.raw->Usage() << "\n";
}

// A batch's clones (ResetAll, ActAll: a RolloutBatch, RMM's branches) read the target cue as a clone reset
// and stepped alone does, in the goal room where the cue is on.
TEST(LocalAgentsTest, ATargetCueNavigatorsClonesResetTogetherReadTheCueAsOneResetAlone) {
  std::unique_ptr<NavigatorAgent> nav = MakeNavigator("learned:" + W().dir + "/nav-go-cue", W().features, 1, 32, 64).value();
  ASSERT_TRUE(nav->batches());
  const sim::Episode& ep = W().episodes[1];
  const sim::Scene& scene = *W().world->Find(ep.view.scan);
  const sim::NavState there = sim::NavState::Start(&scene, ep.goal.end_viewpoints.front(), 0).value();
  const EpisodeContext c{ep.view.target, {{true, "where now?"}, {false, "turn left"}}, {}, History::kAllQa};
  std::unique_ptr<NavigatorAgent> a = nav->Clone(), b = nav->Clone(), alone = nav->Clone();
  const std::vector<NavigatorAgent*> both = {a.get(), b.get()};
  const std::vector<EpisodeContext> contexts = {c, c};
  nav->ResetAll(both, contexts);
  alone->Reset(c);
  const std::vector<const sim::NavState*> states = {&there, &there};
  const std::vector<NavStep> together = nav->ActAll(both, states);
  const NavStep one = alone->Act(there);
  ASSERT_EQ(together.size(), 2u);
  for (const NavStep& s : together) {
    EXPECT_EQ(s.action, one.action);
    EXPECT_NEAR(s.log_prob, one.log_prob, 1e-5);
  }
}

// Issue #28 item 3: a learned navigator reports its policy's entropy at each action and, without acting,
// at the action after the last (what a one-action-longer rollout reports there), one by one or batched.
TEST(LocalAgentsTest, ALearnedNavigatorReportsTheEntropyOfItsNextAction) {
  auto core = W().Core();
  engine::LocalSimulator sim(core, {"admin", server::Role::kAdmin});
  auto nav = MakeNavigator("learned:" + W().dir + "/nav-go", W().features, 1, 8, 8).value();
  auto request = [&](int k) {
    engine::RolloutRequest req;
    req.session = sim.Start(W().Episode(1).episode_id(), "guide", "").value().session_id();
    req.target = W().Episode(1).target();
    req.history = v1::HISTORY_ALL;
    req.dialogue = {{engine::Speaker::kNavigator, "where now?", 0}, {engine::Speaker::kGuide, "turn left", 0}};
    req.max_actions = k;
    req.next_entropy = true;
    return req;
  };
  auto three = RunRollout(*nav, *W().world, sim, nullptr, request(3));
  auto four = RunRollout(*nav, *W().world, sim, nullptr, request(4));
  ASSERT_TRUE(three.ok() && four.ok());
  ASSERT_EQ(three->entropies.size(), 3u);
  ASSERT_EQ(four->entropies.size(), 4u);
  ASSERT_TRUE(three->next_entropy.has_value());
  EXPECT_NEAR(*three->next_entropy, four->entropies[3], 1e-5);
  for (int k = 0; k < 3; ++k) EXPECT_NEAR(three->entropies[k], four->entropies[k], 1e-5);
  for (double h : four->entropies) {
    EXPECT_GT(h, 0);
    EXPECT_LE(h, std::log(6.0) + 1e-9);
  }
  auto batch = RunRolloutBatch(*nav, *W().world, sim, {request(3), request(4)});
  ASSERT_TRUE(batch.ok()) << batch.status();
  ASSERT_TRUE((*batch)[0].next_entropy.has_value());
  EXPECT_NEAR(*(*batch)[0].next_entropy, *three->next_entropy, 1e-5);
  ASSERT_EQ((*batch)[1].entropies.size(), 4u);
  for (int k = 0; k < 4; ++k) EXPECT_NEAR((*batch)[1].entropies[k], four->entropies[k], 1e-5);
  engine::RolloutRequest plain = request(3);
  plain.next_entropy = false;
  auto none = RunRollout(*nav, *W().world, sim, nullptr, plain);
  ASSERT_TRUE(none.ok());
  EXPECT_TRUE(none->entropies.empty());
  EXPECT_FALSE(none->next_entropy.has_value());
}

// A simulator port whose planner view finds no goal (every PlannerView empty).
class NoGoal final : public engine::SimulatorPort {
 public:
  explicit NoGoal(engine::SimulatorPort* inner) : inner_(inner) {}
  absl::StatusOr<v1::Observation> Start(const std::string& e, const std::string& g, const std::string& r) override {
    return inner_->Start(e, g, r);
  }
  absl::StatusOr<v1::Observation> Observe(const std::string& s) override { return inner_->Observe(s); }
  absl::StatusOr<v1::Observation> Act(const std::string& s, v1::Action a) override { return inner_->Act(s, a); }
  absl::StatusOr<std::vector<v1::Observation>> Fork(const std::string& s, int n) override { return inner_->Fork(s, n); }
  absl::Status Close(const std::vector<std::string>& s) override { return inner_->Close(s); }
  absl::StatusOr<v1::PlannerViewResponse> PlannerView(const std::string&) override { return v1::PlannerViewResponse(); }
  absl::StatusOr<v1::Score> Score(const std::string& s) override { return inner_->Score(s); }
  std::string StateOf(const std::string& s) override { return inner_->StateOf(s); }
  void Remember(const std::string& s, const std::string& state) override { inner_->Remember(s, state); }

 private:
  engine::SimulatorPort* inner_;
};

TEST(LocalAgentsTest, WithNoReachableGoalTheTeacherStopsAndTheGuideStillAnswers) {
  auto core = W().Core();
  engine::LocalSimulator sim(core, {"admin", server::Role::kAdmin});
  NoGoal none(&sim);
  auto obs = sim.Start(W().Episode(0).episode_id(), "guide", "");
  ASSERT_TRUE(obs.ok());
  engine::RolloutRequest req;
  req.session = obs->session_id();
  req.target = W().Episode(0).target();
  req.max_actions = 4;
  auto teacher = MakeNavigator("teacher", W().features).value();
  auto out = RunRollout(*teacher, *W().world, sim, &none, req);
  ASSERT_TRUE(out.ok()) << out.status();
  ASSERT_EQ(out->actions.size(), 1u);
  EXPECT_EQ(out->actions[0], v1::ACTION_STOP);
  auto guide = MakeSpeaker("scripted", W().features).value();
  auto obs2 = sim.Start(W().Episode(0).episode_id(), "guide", "");
  auto answers = RunAnswer(*guide, *W().world, sim, none, {obs2->session_id(), req.target, "where now?", 2, 0.6, 1});
  ASSERT_TRUE(answers.ok()) << answers.status();
  EXPECT_EQ(answers->size(), 2u);
  EXPECT_FALSE((*answers)[0].text.empty());
}

TEST(LocalAgentsTest, ARolloutKeepsTheStateAfterTheAskedActions) {
  auto core = W().Core();
  engine::LocalSimulator sim(core, {"admin", server::Role::kAdmin});
  auto nav = MakeNavigator("learned:" + W().dir + "/nav", W().features).value();
  auto a = sim.Start(W().Episode(1).episode_id(), "guide", "").value();
  engine::RolloutRequest req;
  req.session = a.session_id();
  req.target = W().Episode(1).target();
  req.max_actions = 5;
  req.keep_state_after = 3;
  auto five = RunRollout(*nav, *W().world, sim, nullptr, req);
  ASSERT_TRUE(five.ok()) << five.status();
  ASSERT_GE(five->actions.size(), 3u) << "the untrained navigator stopped early: pick another episode";
  // Three actions alone end in the kept state.
  auto b = sim.Start(W().Episode(1).episode_id(), "guide", "").value();
  req.session = b.session_id();
  req.max_actions = 3;
  req.keep_state_after = 0;
  auto three = RunRollout(*nav, *W().world, sim, nullptr, req);
  ASSERT_TRUE(three.ok());
  EXPECT_EQ(three->state, five->kept_state);
  // A session that has stopped cannot be rolled out.
  ASSERT_TRUE(sim.Act(b.session_id(), v1::ACTION_STOP).ok());
  auto stopped = RunRollout(*nav, *W().world, sim, nullptr, req);
  EXPECT_EQ(stopped.status().code(), absl::StatusCode::kFailedPrecondition);
}

// A navigator trained per exchange starts each new dialogue from its encoding, as its examples did; with
// the same dialogue its state carries on. One trained on whole games carries its state across exchanges.
TEST(LocalAgentsTest, APerExchangeNavigatorStartsEachExchangeAfresh) {
  auto core = W().Core();
  engine::LocalSimulator sim(core, {"admin", server::Role::kAdmin});
  for (const char* name : {"nav-exchange", "nav"}) {
    const bool afresh = std::string(name) == "nav-exchange";
    auto nav = MakeNavigator("learned:" + W().dir + "/" + name, W().features).value();
    engine::RolloutRequest req;
    req.target = W().Episode(2).target();
    req.dialogue = {{engine::Speaker::kNavigator, "where is it?", 0}, {engine::Speaker::kGuide, "turn left", 0}};
    req.history = v1::HISTORY_ALL;
    req.max_actions = 3;
    req.session = sim.Start(W().Episode(2).episode_id(), "guide", "").value().session_id();
    auto first = RunRollout(*nav, *W().world, sim, nullptr, req);
    ASSERT_TRUE(first.ok()) << first.status();
    ASSERT_EQ(first->actions.size(), 3u) << "the untrained navigator stopped early: pick another episode";
    const std::string session = req.session;
    // The same dialogue again: the state carries on, both ways (two pieces equal one rollout of 5).
    req.state = first->state;
    req.max_actions = 2;
    auto more = RunRollout(*nav, *W().world, sim, nullptr, req);
    ASSERT_TRUE(more.ok());
    engine::RolloutRequest whole = req;
    whole.state.clear();
    whole.max_actions = 5;
    whole.session = sim.Start(W().Episode(2).episode_id(), "guide", "").value().session_id();
    auto five = RunRollout(*nav, *W().world, sim, nullptr, whole);
    ASSERT_TRUE(five.ok());
    std::vector<double> pieces = first->log_probs;
    pieces.insert(pieces.end(), more->log_probs.begin(), more->log_probs.end());
    EXPECT_EQ(pieces, five->log_probs) << name;
    // A new exchange: from the state of the actions before, or from none, on one fork of the session.
    req.dialogue.push_back({engine::Speaker::kNavigator, "and now?", 5});
    req.dialogue.push_back({engine::Speaker::kGuide, "go up the stairs", 5});
    auto forks = sim.Fork(session, 2).value();
    req.state = more->state;
    req.session = forks[0].session_id();
    auto carried = RunRollout(*nav, *W().world, sim, nullptr, req);
    req.state.clear();
    req.session = forks[1].session_id();
    auto fresh = RunRollout(*nav, *W().world, sim, nullptr, req);
    ASSERT_TRUE(carried.ok() && fresh.ok());
    if (afresh) {
      EXPECT_EQ(carried->log_probs, fresh->log_probs) << name;
    } else {
      EXPECT_NE(carried->log_probs, fresh->log_probs) << name;
    }
  }
}

TEST(LocalAgentsTest, CachedHistoryEncodingsGiveTheSameRollouts) {
  auto core = W().Core();
  engine::LocalSimulator sim(core, {"admin", server::Role::kAdmin});
  const std::string spec = "learned:" + W().dir + "/nav";
  auto plain = MakeNavigator(spec, W().features, 1, 0, 0).value();
  auto cached = MakeNavigator(spec, W().features, 1, 0, 8).value();
  for (int k = 0; k < 3; ++k) {
    engine::RolloutRequest req;
    req.target = W().Episode(k).target();
    req.dialogue = {{engine::Speaker::kNavigator, "where is it?", 0}, {engine::Speaker::kGuide, "go up the stairs", 0}};
    req.history = v1::HISTORY_ALL;
    req.max_actions = 6;
    std::vector<engine::RolloutResult> outs;
    for (NavigatorAgent* nav : {plain.get(), cached.get(), cached.get()}) {  // the second cached one hits
      req.session = sim.Start(W().Episode(k).episode_id(), "guide", "").value().session_id();
      auto out = RunRollout(*nav, *W().world, sim, nullptr, req);
      ASSERT_TRUE(out.ok()) << out.status();
      outs.push_back(*out);
    }
    for (int i : {1, 2}) {
      EXPECT_EQ(outs[i].actions, outs[0].actions);
      EXPECT_EQ(outs[i].log_probs, outs[0].log_probs);
      EXPECT_EQ(outs[i].state, outs[0].state);
    }
  }
}

// Through the step batcher, a history is encoded in pieces: the dialogue from the longest dialogue
// encoded before (the previous exchange's), then the target. The rollouts are those of one encoding.
TEST(LocalAgentsTest, DialoguesEncodedFromTheirEncodedPrefixesGiveTheSameRollouts) {
  auto core = W().Core();
  engine::LocalSimulator sim(core, {"admin", server::Role::kAdmin});
  const std::string spec = "learned:" + W().dir + "/nav";
  auto plain = MakeNavigator(spec, W().features, 1, 0, 0).value();
  auto pieces = MakeNavigator(spec, W().features, 1, 8, 8).value();
  engine::RolloutRequest req;
  req.target = W().Episode(0).target();
  req.history = v1::HISTORY_ALL;
  req.max_actions = 5;
  std::string long_answer;
  for (int i = 0; i < 24; ++i) absl::StrAppend(&long_answer, "go past the table and turn left ");
  const std::vector<std::pair<std::string, std::string>> exchanges = {
      {"where is it?", "go up the stairs"}, {"which way now?", "turn right at the top"}, {"here?", "the room ahead"},
      {"and now?", long_answer}};  // the last history is cut to its last 160 ids
  for (const auto& [question, answer] : exchanges) {
    req.dialogue.push_back({engine::Speaker::kNavigator, question, 0});
    req.dialogue.push_back({engine::Speaker::kGuide, answer, 0});
    std::vector<engine::RolloutResult> outs;
    for (NavigatorAgent* nav : {plain.get(), pieces.get()}) {
      req.session = sim.Start(W().Episode(0).episode_id(), "guide", "").value().session_id();
      auto out = RunRollout(*nav, *W().world, sim, nullptr, req);
      ASSERT_TRUE(out.ok()) << out.status();
      outs.push_back(*out);
    }
    EXPECT_EQ(outs[1].actions, outs[0].actions) << question;
    ASSERT_EQ(outs[1].log_probs.size(), outs[0].log_probs.size());
    for (size_t k = 0; k < outs[0].log_probs.size(); ++k) EXPECT_NEAR(outs[1].log_probs[k], outs[0].log_probs[k], 1e-4);
  }
  // The second exchange's and the third's dialogues started from the one before; the cut one is
  // encoded whole (its start is gone).
  EXPECT_THAT(pieces->Usage(), HasSubstr("dialogue prefixes: 2 found, 1 not"));
  EXPECT_EQ(plain->Usage(), "");
}

TEST(LocalAgentsTest, TheHistoryCacheEncodesEachKeyOnceAndKeepsTheMostRecentlyUsed) {
  HistoryCache cache(2);
  std::atomic<int> encodes{0};
  auto encode = [&] {
    ++encodes;
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
    return NavigatorState{torch::ones({1, 2}), torch::ones({1, 2}), torch::ones({1, 3, 2}), torch::zeros({1, 3}, torch::kBool)};
  };
  // Eight concurrent callers of one key (an RMM step's branches): one encoding.
  std::vector<std::thread> callers;
  for (int i = 0; i < 8; ++i) callers.emplace_back([&] { cache.Get({1, 2}, encode); });
  for (std::thread& t : callers) t.join();
  EXPECT_EQ(encodes.load(), 1);
  EXPECT_EQ(cache.hits(), 7);
  cache.Get({3}, encode);
  cache.Get({1, 2}, encode);  // now the most recent
  cache.Get({4}, encode);     // drops {3}
  EXPECT_EQ(cache.size(), 2);
  const int before = encodes.load();
  cache.Get({3}, encode);
  EXPECT_EQ(encodes.load(), before + 1);
  // A failing encoding reaches its caller and is not cached.
  EXPECT_THROW(cache.Get({9}, [&]() -> NavigatorState { throw std::runtime_error("no"); }), std::runtime_error);
  cache.Get({9}, encode);
  EXPECT_EQ(encodes.load(), before + 2);
}

TEST(LocalAgentsTest, ALibTorchErrorInTheBatcherIsTheCallersNotTheProcesss) {
  ModelSizes sizes;
  sizes.vocab = 20;
  sizes.feature = 8;
  Navigator model(sizes);
  model->eval();
  StepBatcher batcher(model, 4);
  NavigatorState state = model->Encode(torch::ones({1, 3}, torch::kInt64));
  EXPECT_THROW(batcher.Step(state, 0, torch::zeros({1, 5})), std::runtime_error);  // wrong feature size
  NavigatorState again = model->Encode(torch::ones({1, 3}, torch::kInt64));
  EXPECT_EQ(batcher.Step(again, 0, torch::zeros({1, 8})).size(1), 6);  // the worker goes on
}

}  // namespace
}  // namespace navchat::agents
