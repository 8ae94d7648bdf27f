// The game engine with in-process fakes: the simulator core in-process (the built-in sample world)
// and scripted navigator and guide ports. No processes, no sockets.
#include "engine/game.h"

#include <atomic>
#include <cmath>
#include <functional>
#include <map>
#include <mutex>
#include <set>
#include <stdexcept>

#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "engine/local_simulator.h"
#include "engine/options.h"
#include "gmock/gmock.h"
#include "google/protobuf/util/message_differencer.h"
#include "gtest/gtest.h"
#include "simulator/sample_world.h"

namespace navchat::engine {
namespace {

using ::testing::AllOf;
using ::testing::Each;
using ::testing::ElementsAre;
using ::testing::Ge;
using ::testing::HasSubstr;
using ::testing::Le;
using ::testing::SizeIs;

std::shared_ptr<server::SimulatorCore> SampleCore() {
  auto world = sim::LoadWorldFromFiles(sim::SampleWorldFiles().world).value();
  auto episodes = sim::ParseEpisodes(sim::SampleWorldFiles().episodes_json, "sample", *world).value();
  return std::make_shared<server::SimulatorCore>(world, std::vector<server::SplitEpisodes>{{"sample", std::move(episodes)}},
                                                 server::CoreOptions{});
}

v1::Episode FirstEpisode(const server::SimulatorCore& core) {
  auto page = core.ListEpisodes("sample", 0, 10).value();
  v1::Episode ep;
  ep.set_episode_id(*page.episodes[0].id);
  ep.set_scan(page.episodes[0].view->scan);
  ep.set_target(page.episodes[0].view->target);
  return ep;
}

// What the fake navigator does at one step: the action and its log-probability.
struct Step {
  v1::Action action;
  double log_prob;
};
using Policy = std::function<Step(const RolloutRequest&, int k, const v1::Observation&)>;

// Never stops: forward where something is in view, else right; greedy -0.1 a step, sampled -1.
Step Wander(const RolloutRequest& r, int k, const v1::Observation& o) {
  if (r.sample) {
    const uint64_t pick = MixSeed(r.seed, {static_cast<uint64_t>(k)}) % 3;
    const v1::Action a = pick == 0 && !o.navigable().empty() ? v1::ACTION_FORWARD : pick == 1 ? v1::ACTION_LEFT : v1::ACTION_RIGHT;
    return {a, -1.0 - static_cast<double>(pick) / 10};
  }
  return {o.navigable().empty() ? v1::ACTION_RIGHT : v1::ACTION_FORWARD, -0.1};
}

// A navigator port over the simulator port: takes the policy's actions; its state counts its actions.
class FakeNavigator final : public NavigatorPort {
 public:
  FakeNavigator(SimulatorPort* sim, Policy policy) : sim_(sim), policy_(std::move(policy)) {}
  absl::StatusOr<v1::AgentInfo> Describe() override {
    v1::AgentInfo info;
    info.set_kind("navigator");
    info.set_policy("fake");
    return info;
  }
  absl::StatusOr<std::vector<Utterance>> Ask(const AskRequest& r) override {
    std::lock_guard<std::mutex> lock(mu_);
    asks.push_back(r);
    std::vector<Utterance> out;
    for (int i = 0; i < r.n; ++i) out.push_back({absl::StrCat("q", r.turn, "-", i), -1.0 * i});
    return out;
  }
  absl::StatusOr<RolloutResult> Rollout(const RolloutRequest& r) override {
    {
      std::lock_guard<std::mutex> lock(mu_);
      rollouts.push_back(r);
      if (fail_at > 0 && static_cast<int>(rollouts.size()) == fail_at) return absl::UnavailableError("boom");
    }
    if (throws) throw std::runtime_error("kaboom");
    int before = 0;
    if (!r.state.empty() && !absl::SimpleAtoi(r.state, &before)) return absl::InvalidArgumentError("state");
    absl::StatusOr<v1::Observation> obs = sim_->Observe(r.session);
    if (!obs.ok()) return obs.status();
    RolloutResult out;
    const int max_actions = ask_each ? 1 : r.max_actions;
    for (int k = 0; k < max_actions; ++k) {
      if (leave_after > 0 && ++acted_ > leave_after) {
        out.abandoned = "the person left";
        return out;
      }
      const Step s = policy_(r, k, *obs);
      obs = sim_->Act(r.session, s.action);
      if (!obs.ok()) return obs.status();
      out.actions.push_back(s.action);
      out.log_probs.push_back(s.log_prob);
      out.observations.push_back(*obs);
      if (r.next_entropy && entropy_at) out.entropies.push_back(entropy_at(before + k));
      if (k + 1 == r.keep_state_after) out.kept_state = absl::StrCat(before + k + 1);
      if (obs->stopped()) break;
    }
    out.stopped = obs->stopped();
    if (r.next_entropy && entropy_at && !out.stopped) out.next_entropy = entropy_at(before + static_cast<int>(out.actions.size()));
    out.ask = ask_each && r.questions_left > 0;
    out.state = absl::StrCat(before + static_cast<int>(out.actions.size()));
    if (malformed) out.observations.clear();
    return out;
  }
  // With `batch`, an RMM step's rollouts one after the other in one call (as a batching navigator
  // answers them); else UNIMPLEMENTED, and the engine sends them one by one.
  absl::StatusOr<std::vector<RolloutResult>> RolloutBatch(const std::vector<RolloutRequest>& requests) override {
    if (!batch) return absl::UnimplementedError("no RolloutBatch");
    ++batch_calls;
    std::vector<RolloutResult> out;
    for (const RolloutRequest& r : requests) {
      absl::StatusOr<RolloutResult> one = Rollout(r);
      if (!one.ok()) return one.status();
      out.push_back(*std::move(one));
    }
    return out;
  }
  std::vector<RolloutRequest> Requests() {
    std::lock_guard<std::mutex> lock(mu_);
    return rollouts;
  }
  int fail_at = 0;  // fail that Rollout call (1-based)
  bool malformed = false;  // answer with actions but no observations
  bool throws = false;     // throw from Rollout
  bool ask_each = false;   // one action a Rollout, then ask (as a person may)
  int leave_after = 0;     // leave (RolloutResult.abandoned) after that many actions in all
  bool batch = false;      // answer RolloutBatch
  std::atomic<int> batch_calls{0};
  // When asked, the policy's entropy before the game's n-th action (n counted along the branch).
  std::function<double(int)> entropy_at;
  std::vector<AskRequest> asks;
  std::vector<RolloutRequest> rollouts;

 private:
  SimulatorPort* sim_;
  Policy policy_;
  std::mutex mu_;
  int acted_ = 0;
};

class FakeGuide final : public GuidePort {
 public:
  absl::StatusOr<v1::AgentInfo> Describe() override {
    v1::AgentInfo info;
    info.set_kind("guide");
    info.set_policy("fake");
    return info;
  }
  absl::StatusOr<std::vector<Utterance>> Answer(const AnswerRequest& r) override {
    std::lock_guard<std::mutex> lock(mu_);
    answers.push_back(r);
    if (fail) return absl::InternalError("guide down");
    if (abort_at > 0 && static_cast<int>(answers.size()) == abort_at) return absl::AbortedError("the person left");
    std::vector<Utterance> out;
    for (int i = 0; i < r.n; ++i) out.push_back({absl::StrCat("a", i), 0});
    return out;
  }
  std::vector<AnswerRequest> answers;
  bool fail = false;
  int abort_at = 0;  // answer ABORTED at that call (1-based): the player left

 private:
  std::mutex mu_;
};

struct Table {
  std::shared_ptr<server::SimulatorCore> core = SampleCore();
  LocalSimulator sim{core, {"admin", server::Role::kAdmin}};
  FakeNavigator navigator;
  FakeGuide guide;
  Executor executor{8};
  GameEngine engine{{&sim, &navigator, &guide, "guide"}, &executor};
  v1::Episode episode = FirstEpisode(*core);
  explicit Table(Policy policy = Wander) : navigator(&sim, std::move(policy)) {}
  absl::StatusOr<v1::GameRecord> Play(v1::GameOptions o) { return engine.Play(episode, o, &sim); }
};

std::vector<int> NavIdx(const v1::GameRecord& r) {
  std::vector<int> out;
  for (const v1::Exchange& e : r.exchanges()) out.push_back(e.nav_idx());
  return out;
}

TEST(GameEngineTest, TheFirstQuestionComesBeforeTheFirstActionThenEveryAskEvery) {
  Table t;
  v1::GameOptions o;
  o.set_ask_every(3);
  o.set_max_actions(14);
  auto r = t.Play(o);
  ASSERT_TRUE(r.ok()) << r.status();
  EXPECT_THAT(NavIdx(*r), ElementsAre(0, 3, 6, 9, 12));
  EXPECT_EQ(r->actions_size(), 14);
  EXPECT_EQ(r->trajectory_size(), 15);
  EXPECT_EQ(r->end_reason(), "max_actions");
  EXPECT_TRUE(r->has_score());
  EXPECT_EQ(r->agents().navigator().policy(), "fake");
  // Every rollout between questions was asked for the actions left to the next one, greedily.
  for (const RolloutRequest& q : t.navigator.Requests()) {
    EXPECT_FALSE(q.sample);
    EXPECT_THAT(q.max_actions, AllOf(Ge(1), Le(3)));
  }
  EXPECT_EQ(t.core->num_sessions(), 0);
}

TEST(GameEngineTest, AtMostTwentyExchangesAndEightyActions) {
  Table t;
  v1::GameOptions o;  // defaults: every 4, 20 exchanges, 80 actions
  auto r = t.Play(o);
  ASSERT_TRUE(r.ok()) << r.status();
  EXPECT_EQ(r->exchanges_size(), 20);
  EXPECT_EQ(r->actions_size(), 80);
  o.set_ask_every(2);  // questions would run out after 40 actions; navigation goes on to 80
  auto dense = t.Play(o);
  ASSERT_TRUE(dense.ok()) << dense.status();
  EXPECT_EQ(dense->exchanges_size(), 20);
  EXPECT_EQ(dense->exchanges(19).nav_idx(), 38);
  EXPECT_EQ(dense->actions_size(), 80);
}

TEST(GameEngineTest, AStopEndsTheGame) {
  Table t([](const RolloutRequest&, int k, const v1::Observation& o) -> Step {
    if (o.steps() >= 6) return {v1::ACTION_STOP, -0.1};
    return Wander(RolloutRequest{}, k, o);
  });
  auto r = t.Play({});
  ASSERT_TRUE(r.ok()) << r.status();
  EXPECT_EQ(r->end_reason(), "stopped");
  EXPECT_EQ(r->actions_size(), 7);
  EXPECT_EQ(r->actions(6), v1::ACTION_STOP);
}

TEST(GameEngineTest, ANavigatorThatAsksGetsTheNextQuestionAtOnceWhileQuestionsAreLeft) {
  Table t;
  t.navigator.ask_each = true;
  v1::GameOptions o;
  o.set_ask_every(50);
  o.set_max_actions(9);
  o.set_max_exchanges(5);
  auto r = t.Play(o);
  ASSERT_TRUE(r.ok()) << r.status();
  EXPECT_THAT(NavIdx(*r), ElementsAre(0, 1, 2, 3, 4));  // asked after every action, until none were left
  EXPECT_EQ(r->actions_size(), 9);
  std::vector<int> left;
  for (const RolloutRequest& q : t.navigator.Requests()) left.push_back(q.questions_left);
  EXPECT_THAT(left, ElementsAre(4, 3, 2, 1, 0, 0, 0, 0, 0));
}

TEST(GameEngineTest, APlayerWhoLeavesEndsTheGameAsAbandonedWithTheRecordSoFar) {
  Table t;
  t.guide.abort_at = 2;
  v1::GameOptions o;
  o.set_ask_every(3);
  auto r = t.Play(o);
  ASSERT_TRUE(r.ok()) << r.status();
  EXPECT_EQ(r->end_reason(), "abandoned");
  EXPECT_THAT(r->abandoned(), HasSubstr("guide Answer: the person left"));
  EXPECT_EQ(r->exchanges_size(), 1);
  EXPECT_EQ(r->actions_size(), 3);
  EXPECT_TRUE(r->has_score());  // scored as it stands
  EXPECT_EQ(t.core->num_sessions(), 0);
  // The guide was handed the dialogue before each question.
  ASSERT_EQ(t.guide.answers.size(), 2u);
  EXPECT_TRUE(t.guide.answers[0].dialogue.empty());
  ASSERT_EQ(t.guide.answers[1].dialogue.size(), 2u);
  EXPECT_EQ(t.guide.answers[1].dialogue[1].text, "a0");
  // Any other failure still fails the game.
  t.guide.abort_at = 0;
  t.guide.fail = true;
  EXPECT_FALSE(t.Play(o).ok());
}

// SecurityRegression: a person navigator who asked, moved and left mid-rollout got a record of 0
// actions and a 1-point trajectory while its score counted every point the simulator saw.
TEST(GameEngineTest, APlayerWhoLeavesMidRolloutKeepsTheActionsThatReachedTheSimulator) {
  Table t;
  t.navigator.leave_after = 5;
  v1::GameOptions o;
  o.set_ask_every(80);
  auto r = t.Play(o);
  ASSERT_TRUE(r.ok()) << r.status();
  EXPECT_EQ(r->end_reason(), "abandoned");
  EXPECT_THAT(r->abandoned(), HasSubstr("navigator Rollout: the person left"));
  EXPECT_EQ(r->actions_size(), 5);
  EXPECT_EQ(r->trajectory_size(), 6);
  ASSERT_TRUE(r->has_score());
  EXPECT_EQ(r->score().gp_per_point_size(), r->trajectory_size());  // the record and its score agree
  // Leaving at the first choice of a rollout (no action in it) ends the game the same way.
  Table at_question;
  at_question.navigator.leave_after = 3;
  o.set_ask_every(3);
  r = at_question.Play(o);
  ASSERT_TRUE(r.ok()) << r.status();
  EXPECT_EQ(r->end_reason(), "abandoned");
  EXPECT_EQ(r->actions_size(), 3);
  EXPECT_EQ(r->score().gp_per_point_size(), 4);
}

TEST(GameEngineTest, RmmBranchesAreNTimesNTimesNForksWithOneArgmaxAndSampledRollouts) {
  Table t;
  v1::GameOptions o;
  o.set_branches(3);
  o.set_max_actions(12);
  o.set_seed(5);
  auto r = t.Play(o);
  ASSERT_TRUE(r.ok()) << r.status();
  ASSERT_THAT(NavIdx(*r), ElementsAre(0, 4, 8));  // the 5-action horizon keeps the 4-action spacing
  ASSERT_EQ(r->branch_choices_size(), 3);
  for (const v1::BranchChoice& c : r->branch_choices()) {
    ASSERT_EQ(c.branches_size(), 27);
    EXPECT_GE(c.concurrent(), 1);
    std::set<std::tuple<int, int, int>> seen;
    for (int b = 0; b < 27; ++b) {
      const v1::Branch& br = c.branches(b);
      EXPECT_EQ(b, (br.question_index() * 3 + br.answer_index()) * 3 + br.rollout_index());
      seen.insert({br.question_index(), br.answer_index(), br.rollout_index()});
      EXPECT_EQ(br.question(), absl::StrCat("q", c.exchange(), "-", br.question_index()));
      EXPECT_EQ(br.answer(), absl::StrCat("a", br.answer_index()));
      double sum = 0;
      for (double lp : br.log_probs()) sum += lp;
      EXPECT_DOUBLE_EQ(br.value(), sum);  // the paper's rule: the most probable sequence
      EXPECT_EQ(br.actions_size(), c.exchange() == 2 ? 4 : 5);  // 12 actions: 4 are left at the last
    }
    EXPECT_THAT(seen, SizeIs(27));
    // The argmax rollouts (-0.1 a step) beat every sampled one (-1 or less); ties go to the first.
    EXPECT_EQ(c.chosen(), 0);
    EXPECT_EQ(c.adopted_actions(), 4);
  }
  EXPECT_EQ(r->exchanges(1).question(), "q1-0");
  EXPECT_EQ(r->exchanges(1).answer(), "a0");
  // One Ask of n=3 per question, three Answers of n=3.
  ASSERT_THAT(t.navigator.asks, SizeIs(3));
  EXPECT_EQ(t.navigator.asks[0].n, 3);
  EXPECT_THAT(t.guide.answers, SizeIs(9));
  // Per branch point: 9 argmax rollouts and 18 sampled, each sampled one with its own seed.
  std::set<uint64_t> seeds;
  int sampled = 0;
  for (const RolloutRequest& q : t.navigator.Requests()) {
    if (q.sample) {
      ++sampled;
      seeds.insert(q.seed);
      EXPECT_THAT(q.dialogue, SizeIs(2 * (1 + q.dialogue.back().nav_idx / 4)));
    }
    // Rolled out 5 ahead, 4 kept; at the last question only 4 actions are left, all kept.
    EXPECT_EQ(q.keep_state_after, q.max_actions == 5 ? 4 : 0);
  }
  EXPECT_EQ(sampled, 3 * 18);
  EXPECT_THAT(seeds, SizeIs(3 * 18));
  // The game went on from the chosen branch's first 4 actions, with its state after them.
  EXPECT_EQ(r->actions_size(), 12);
  for (int k = 0; k < 4; ++k) EXPECT_EQ(r->actions(k), r->branch_choices(0).branches(0).actions(k));
  EXPECT_EQ(t.core->num_sessions(), 0);  // losers, replayed winners and the game's session all closed
}

// Issue #28: an RMM step's rollouts in one RolloutBatch call record the game that one call a rollout
// records (the calls counted as the rollouts, so budgets hold alike); a batch that fails fails its game
// and leaves no session open.
TEST(GameEngineTest, ABatchedStepRecordsWhatOneRolloutACallRecordsAndAFailedBatchClosesItsForks) {
  v1::GameOptions o;
  o.set_branches(3);
  o.set_max_actions(12);
  o.set_seed(5);
  Table batched, single;
  batched.navigator.batch = true;
  auto a = batched.Play(o), b = single.Play(o);
  ASSERT_TRUE(a.ok()) << a.status();
  ASSERT_TRUE(b.ok()) << b.status();
  EXPECT_EQ(batched.navigator.batch_calls.load(), 3);
  EXPECT_EQ(std::vector<int>(a->actions().begin(), a->actions().end()), std::vector<int>(b->actions().begin(), b->actions().end()));
  EXPECT_EQ(a->calls(), b->calls());
  EXPECT_EQ(a->rollouts(), 3 * 27);
  EXPECT_EQ(a->rollouts(), b->rollouts());
  ASSERT_EQ(a->branch_choices_size(), b->branch_choices_size());
  for (int c = 0; c < a->branch_choices_size(); ++c) {
    v1::BranchChoice x = a->branch_choices(c), y = b->branch_choices(c);
    EXPECT_EQ(x.concurrent(), 27);
    x.clear_concurrent();
    y.clear_concurrent();
    EXPECT_EQ(x.DebugString(), y.DebugString());
  }
  // A budget that affords two RMM steps of one-by-one calls affords the same two batched.
  o.set_budget(a->branch_choices(1).branches_size() * 2 + 40);
  auto ab = Table().Play(o);
  Table budget_batched;
  budget_batched.navigator.batch = true;
  auto bb = budget_batched.Play(o);
  ASSERT_TRUE(ab.ok() && bb.ok());
  EXPECT_EQ(ab->calls(), bb->calls());
  EXPECT_EQ(ab->branch_choices_size(), bb->branch_choices_size());
  EXPECT_EQ(ab->end_reason(), bb->end_reason());
  // The 40th rollout is the second step's 13th: the batch fails, the game with it, its forks closed.
  o.set_budget(0);
  Table failing;
  failing.navigator.batch = true;
  failing.navigator.fail_at = 40;
  auto f = failing.Play(o);
  ASSERT_FALSE(f.ok());
  EXPECT_THAT(f.status().message(), HasSubstr("navigator RolloutBatch: boom"));
  EXPECT_EQ(failing.core->num_sessions(), 0);
}

// Issue #28 item 3: with a branch entropy, RMM branches only where the navigator is unsure of its next
// action (and where it is not known: the first question); the other questions are plain exchanges.
TEST(GameEngineTest, ABranchEntropyBranchesOnlyWhereTheNavigatorIsUnsure) {
  Table t;
  t.navigator.entropy_at = [](int n) { return n == 4 ? 1.5 : 0.2; };
  v1::GameOptions o;
  o.set_branches(3);
  o.set_max_actions(12);
  o.set_seed(5);
  o.set_branch_entropy(1.0);
  auto r = t.Play(o);
  ASSERT_TRUE(r.ok()) << r.status();
  ASSERT_THAT(NavIdx(*r), ElementsAre(0, 4, 8));
  ASSERT_EQ(r->branch_choices_size(), 2);
  EXPECT_EQ(r->branch_choices(0).exchange(), 0);
  EXPECT_EQ(r->branch_choices(1).exchange(), 1);
  EXPECT_FALSE(r->exchanges(0).has_entropy());  // the first question: unknown, so it branched
  EXPECT_DOUBLE_EQ(r->exchanges(1).entropy(), 1.5);
  EXPECT_DOUBLE_EQ(r->exchanges(2).entropy(), 0.2);  // below 1.0: asked and answered once
  EXPECT_EQ(r->exchanges(2).question(), "q2-0");
  EXPECT_EQ(r->rollouts(), 27 + 27 + 1);
  EXPECT_EQ(r->actions_size(), 12);
  for (const RolloutRequest& q : t.navigator.Requests()) EXPECT_TRUE(q.next_entropy);
  // At 0 (the paper) every question branches, and no entropy is asked for.
  Table paper;
  paper.navigator.entropy_at = t.navigator.entropy_at;
  o.set_branch_entropy(0);
  r = paper.Play(o);
  ASSERT_TRUE(r.ok()) << r.status();
  EXPECT_EQ(r->branch_choices_size(), 3);
  EXPECT_EQ(r->rollouts(), 3 * 27);
  for (const RolloutRequest& q : paper.navigator.Requests()) EXPECT_FALSE(q.next_entropy);
  for (double bad : {-0.5, std::nan(""), 11.0}) {
    o.set_branch_entropy(bad);
    EXPECT_THAT(paper.Play(o).status().message(), HasSubstr("options.branch_entropy"));
  }
}

TEST(GameEngineTest, TheStateAfterTheAdoptedActionsCarriesOn) {
  Table t;
  v1::GameOptions o;
  o.set_branches(2);
  o.set_max_actions(9);
  auto r = t.Play(o);
  ASSERT_TRUE(r.ok()) << r.status();
  ASSERT_THAT(NavIdx(*r), ElementsAre(0, 4, 8));
  // The fake's state counts actions: each branch point's rollouts start from the adopted count.
  for (const RolloutRequest& q : t.navigator.Requests()) {
    const int nav_idx = q.dialogue.empty() ? 0 : q.dialogue.back().nav_idx;
    EXPECT_EQ(q.state, nav_idx == 0 ? "" : absl::StrCat(nav_idx)) << q.max_actions;
  }
  EXPECT_EQ(r->actions_size(), 9);
}

TEST(GameEngineTest, TheSameSeedPlaysTheSameGame) {
  v1::GameOptions o;
  o.set_branches(2);
  o.set_max_actions(16);
  o.set_rule(v1::BRANCH_RULE_MEAN_CONFIDENCE);
  o.set_seed(11);
  auto Game = [&](uint64_t seed) {
    Table t([](const RolloutRequest& r, int k, const v1::Observation& obs) -> Step {
      // Sampled rollouts score by their seed, so which branch wins depends on the seeds.
      Step s = Wander(r, k, obs);
      if (r.sample) s.log_prob = -0.05 * static_cast<double>(MixSeed(r.seed, {}) % 5);
      return s;
    });
    o.set_seed(seed);
    return t.Play(o).value();
  };
  const v1::GameRecord a = Game(11), b = Game(11), c = Game(12);
  google::protobuf::util::MessageDifferencer same;
  same.IgnoreField(v1::Observation::descriptor()->FindFieldByName("session_id"));
  same.IgnoreField(v1::BranchChoice::descriptor()->FindFieldByName("concurrent"));  // timing, not a decision
  EXPECT_TRUE(same.Compare(a, b));
  EXPECT_FALSE(same.Compare(a, c));
}

// Branch a0 stops at once (-0.5); branch a1 walks its 5 actions at -0.2 each (-1.0 in all).
Step ByAnswer(const RolloutRequest& r, int k, const v1::Observation& o) {
  if (!r.dialogue.empty() && r.dialogue.back().text == "a0" && r.max_actions == 5) return {v1::ACTION_STOP, -0.5};
  Step s = Wander(RolloutRequest{}, k, o);
  s.log_prob = -0.2;
  return s;
}

TEST(GameEngineTest, ConfidenceSumsLogProbabilitiesAndMeanConfidenceNormalisesThem) {
  v1::GameOptions o;
  o.set_branches(2);
  o.set_rollouts(1);
  o.set_max_actions(12);
  {
    Table t(ByAnswer);
    auto r = t.Play(o);
    ASSERT_TRUE(r.ok()) << r.status();
    EXPECT_EQ(r->options().rule(), v1::BRANCH_RULE_CONFIDENCE);
    EXPECT_EQ(r->branch_choices(0).branches(r->branch_choices(0).chosen()).answer(), "a0");
    EXPECT_EQ(r->end_reason(), "stopped");
    EXPECT_EQ(r->actions_size(), 1);
  }
  {
    Table t(ByAnswer);
    o.set_rule(v1::BRANCH_RULE_MEAN_CONFIDENCE);
    auto r = t.Play(o);
    ASSERT_TRUE(r.ok()) << r.status();
    const v1::BranchChoice& c = r->branch_choices(0);
    EXPECT_EQ(c.branches(c.chosen()).answer(), "a1");
    EXPECT_NEAR(c.branches(c.chosen()).value(), -0.2, 1e-12);
    EXPECT_EQ(r->actions_size(), 12);
  }
}

// The horizon rule scores a stop over the actions it did not take: a0's stop at -0.5 is -2.5 over the 5
// actions, below a1's five moves (-1.0), so a0 is not chosen for being short; a stop surer than the moves
// (-0.05 a step against -0.2) still wins.
TEST(GameEngineTest, HorizonConfidenceChoosesNoBranchForBeingShort) {
  v1::GameOptions o;
  o.set_branches(2);
  o.set_rollouts(1);
  o.set_max_actions(12);
  o.set_rule(v1::BRANCH_RULE_HORIZON_CONFIDENCE);
  {
    Table t(ByAnswer);
    auto r = t.Play(o);
    ASSERT_TRUE(r.ok()) << r.status();
    const v1::BranchChoice& c = r->branch_choices(0);
    EXPECT_EQ(c.branches(c.chosen()).answer(), "a1");
    EXPECT_NEAR(c.branches(c.chosen()).value(), -1.0, 1e-12);
    ASSERT_EQ(c.branches(0).answer(), "a0");
    EXPECT_NEAR(c.branches(0).value(), -2.5, 1e-12);  // its one stop, held for the 5 actions asked
    EXPECT_EQ(r->actions_size(), 12);
    EXPECT_NE(r->end_reason(), "stopped");
  }
  {
    Table t([](const RolloutRequest& r, int k, const v1::Observation& obs) -> Step {
      Step s = ByAnswer(r, k, obs);
      if (s.action == v1::ACTION_STOP) s.log_prob = -0.05;
      return s;
    });
    auto r = t.Play(o);
    ASSERT_TRUE(r.ok()) << r.status();
    const v1::BranchChoice& c = r->branch_choices(0);
    EXPECT_EQ(c.branches(c.chosen()).answer(), "a0");
    EXPECT_NEAR(c.branches(c.chosen()).value(), -0.25, 1e-12);
    EXPECT_EQ(r->end_reason(), "stopped");
  }
}

TEST(GameEngineTest, TheProgressRuleFollowsTheMostGoalProgressFromTheScorer) {
  Table t;
  v1::GameOptions o;
  o.set_branches(2);
  o.set_rule(v1::BRANCH_RULE_PROGRESS);
  o.set_max_actions(12);
  auto r = t.Play(o);
  ASSERT_TRUE(r.ok()) << r.status();
  for (const v1::BranchChoice& c : r->branch_choices()) {
    double best = -1e9;
    for (const v1::Branch& b : c.branches()) best = std::max(best, b.value());
    EXPECT_NEAR(c.branches(c.chosen()).value(), best, 1e-5);
    for (int b = 0; b < c.chosen(); ++b) EXPECT_LT(c.branches(b).value(), best - 1e-5);
  }
  // Without an evaluator's scores the rule cannot be played: refused before any session starts.
  const size_t before = t.navigator.Requests().size();
  auto unscored = t.engine.Play(t.episode, o, nullptr);
  EXPECT_EQ(unscored.status().code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_THAT(unscored.status().message(), HasSubstr("evaluator"));
  EXPECT_EQ(t.navigator.Requests().size(), before);
  EXPECT_EQ(t.core->num_sessions(), 0);
}

TEST(GameEngineTest, ABudgetBoundsTheCallsOfAGame) {
  Table t;
  v1::GameOptions o;
  o.set_budget(12);
  auto r = t.Play(o);
  ASSERT_TRUE(r.ok()) << r.status();
  EXPECT_EQ(r->end_reason(), "budget");
  EXPECT_LE(r->calls(), 12);
  o.set_branches(3);  // an RMM step costs more than the budget: plain exchanges instead
  o.set_budget(30);
  auto rmm = t.Play(o);
  ASSERT_TRUE(rmm.ok()) << rmm.status();
  EXPECT_EQ(rmm->branch_choices_size(), 0);
  EXPECT_LE(rmm->calls(), 30);
  EXPECT_EQ(rmm->end_reason(), "budget");
}

TEST(GameEngineTest, AnAgentFailingMidGameFailsThatGameWithItsErrorAndNotTheNext) {
  Table t;
  t.navigator.fail_at = 3;
  v1::GameOptions o;
  o.set_branches(2);
  auto r = t.Play(o);
  EXPECT_EQ(r.status().code(), absl::StatusCode::kUnavailable);
  EXPECT_THAT(r.status().message(), HasSubstr("navigator Rollout: boom"));
  EXPECT_EQ(t.core->num_sessions(), 0);  // the branches and the game's session were closed
  auto next = t.Play(o);
  EXPECT_TRUE(next.ok()) << next.status();
  t.guide.fail = true;
  auto no_guide = t.Play(o);
  EXPECT_THAT(no_guide.status().message(), HasSubstr("guide Answer: guide down"));
  EXPECT_EQ(t.core->num_sessions(), 0);
}

TEST(GameEngineTest, AMalformedOrThrowingNavigatorFailsItsGameNotTheEngine) {
  Table t;
  t.navigator.malformed = true;
  v1::GameOptions o;
  auto r = t.Play(o);
  EXPECT_EQ(r.status().code(), absl::StatusCode::kInternal);
  EXPECT_THAT(r.status().message(), HasSubstr("0 observations"));
  o.set_branches(2);
  EXPECT_THAT(t.Play(o).status().message(), HasSubstr("0 observations"));
  t.navigator.malformed = false;
  t.navigator.throws = true;
  auto thrown = t.Play(o);
  EXPECT_EQ(thrown.status().code(), absl::StatusCode::kInternal);
  EXPECT_THAT(thrown.status().message(), HasSubstr("navigator Rollout: threw: kaboom"));
  EXPECT_EQ(t.core->num_sessions(), 0);
}

// NDH: the instance's human dialogue, fixed, under the condition asked; no question, no guide call.
TEST(GameEngineTest, NdhHandsTheNavigatorTheInstancesDialogueAndNeverAsks) {
  std::shared_ptr<server::SimulatorCore> core = SampleCore();
  std::vector<absl::StatusCode> guide_reads;
  Table t;  // its executor and guide
  LocalSimulator sim(core, {"nav", server::Role::kNavigator});
  LocalSimulator scorer(core, {"eval", server::Role::kEvaluator});
  FakeNavigator navigator(&sim, [&](const RolloutRequest& r, int k, const v1::Observation& o) -> Step {
    guide_reads.push_back(core->Planner({"guide", server::Role::kGuide}, r.session, 5).status().code());
    if (o.steps() >= 6) return {v1::ACTION_STOP, -0.1};
    return Wander(RolloutRequest{}, k, o);
  });
  GameEngine engine({&sim, &navigator, &t.guide, "guide"}, &t.executor);
  v1::Episode ep = FirstEpisode(*core);
  const std::vector<std::pair<std::string, std::string>> turns = {
      {"navigator", "is the plant upstairs?"}, {"guide", "no, go through the door"},
      {"navigator", "this one?"}, {"guide", "yes, then left"}};
  for (const auto& [who, text] : turns) {
    v1::DialogTurn* d = ep.add_history();
    d->set_speaker(who);
    d->set_message(text);
    d->set_nav_idx(3);
  }
  v1::GameOptions o;
  o.set_task(v1::TASK_NDH);
  o.set_history(v1::HISTORY_LAST_QA);
  auto r = engine.Play(ep, o, &scorer);
  ASSERT_TRUE(r.ok()) << r.status();
  EXPECT_EQ(r->end_reason(), "stopped");
  EXPECT_EQ(r->actions_size(), 7);
  EXPECT_EQ(r->exchanges_size(), 0);
  EXPECT_EQ(r->options().max_exchanges(), 0);
  EXPECT_EQ(r->options().task(), v1::TASK_NDH);
  EXPECT_TRUE(navigator.asks.empty());
  EXPECT_TRUE(t.guide.answers.empty());
  EXPECT_TRUE(r->has_score());
  ASSERT_FALSE(navigator.rollouts.empty());
  EXPECT_EQ(navigator.rollouts[0].max_actions, 80);  // no question to stop at
  for (const RolloutRequest& q : navigator.rollouts) {
    EXPECT_EQ(q.history, v1::HISTORY_LAST_QA);
    EXPECT_EQ(q.questions_left, 0);
    ASSERT_EQ(q.dialogue.size(), 4u);  // the condition picks what is read of the whole dialogue
    for (size_t i = 0; i < turns.size(); ++i) {
      EXPECT_EQ(q.dialogue[i].speaker, i % 2 == 0 ? Speaker::kNavigator : Speaker::kGuide);
      EXPECT_EQ(q.dialogue[i].text, turns[i].second);
      EXPECT_EQ(q.dialogue[i].nav_idx, 0);  // said before the start
    }
  }
  EXPECT_THAT(guide_reads, Each(absl::StatusCode::kPermissionDenied));
  EXPECT_EQ(guide_reads.size(), 7u);

  // An engine with no guide at all plays NDH, and nothing else.
  GameEngine ndh_only({&sim, &navigator, nullptr, "guide"}, &t.executor);
  auto alone = ndh_only.Play(ep, o, &scorer);
  ASSERT_TRUE(alone.ok()) << alone.status();
  EXPECT_EQ(alone->agents().guide().policy(), "none");
  EXPECT_EQ(alone->actions_size(), 7);
  EXPECT_THAT(ndh_only.Play(ep, v1::GameOptions(), &scorer).status().message(), HasSubstr("no guide"));
  // There is no question to branch at.
  o.set_branches(3);
  EXPECT_THAT(engine.Play(ep, o, &scorer).status().message(), HasSubstr("options.branches: 3, the NDH task asks no questions"));
  o.set_branches(1);
  ep.mutable_history(1)->set_speaker("ghost");
  EXPECT_THAT(engine.Play(ep, o, &scorer).status().message(), HasSubstr("history: dialogue[1].speaker"));
}

TEST(GameEngineTest, OptionsOutOfRangeAreRefusedNamingTheField) {
  Table t;
  v1::GameOptions o;
  o.set_branches(5);
  EXPECT_THAT(t.Play(o).status().message(), HasSubstr("options.branches"));
  o.set_branches(4);
  o.set_rollouts(5);
  EXPECT_THAT(t.Play(o).status().message(), HasSubstr("options.rollouts"));
  o.set_rollouts(0);
  o.set_ask_every(81);
  EXPECT_THAT(t.Play(o).status().message(), HasSubstr("options.ask_every"));
  auto n = NormalizeGameOptions(v1::GameOptions());
  ASSERT_TRUE(n.ok());
  EXPECT_EQ(n->rollouts(), 1);
  EXPECT_EQ(n->rule(), v1::BRANCH_RULE_CONFIDENCE);
  EXPECT_EQ(n->ask_every(), 4);
  EXPECT_EQ(n->horizon_actions(), 5);
}

TEST(GameEngineTest, TheExecutorBoundsConcurrency) {
  Executor one(1);
  std::atomic<int> running{0}, most{0};
  std::vector<std::future<int>> f;
  for (int i = 0; i < 20; ++i) {
    f.push_back(one.Submit([&, i] {
      most = std::max(most.load(), ++running);
      std::this_thread::sleep_for(std::chrono::milliseconds(1));
      --running;
      return i;
    }));
  }
  for (int i = 0; i < 20; ++i) EXPECT_EQ(f[i].get(), i);
  EXPECT_EQ(most.load(), 1);
}

}  // namespace
}  // namespace navchat::engine
