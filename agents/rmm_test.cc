// RMM training on a generated world: the RL term reaches the policy, the critic learns, a tiny game set
// improves, a resumed run repeats an uninterrupted one, and bad checkpoints are refused up front.
#include "agents/rmm.h"

#include <cmath>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <map>

#include <arpa/inet.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <unistd.h>

#include "absl/strings/str_cat.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "nlohmann/json.hpp"
#include "simulator/house_gen.h"

namespace navchat::agents {
namespace {

using ::testing::HasSubstr;

struct Fixture {
  sim::GeneratedWorld gen = sim::GenerateWorld({.houses = 3, .seed = 41}).value();
  std::shared_ptr<const sim::World> world = sim::LoadWorldFromFiles(gen.files).value();
  std::shared_ptr<const sim::FeatureStore> features = sim::FeatureStore::Semantic(world);
  std::vector<sim::Episode> episodes = sim::GeneratedEpisodes(gen, *world).value();
  Vocab vocab = BuildVocab(episodes, 1);
  ModelSizes sizes;
  std::vector<SpeakerExample> speaker_examples;
  Fixture() {
    episodes.resize(std::min<size_t>(episodes.size(), 4));
    sizes.vocab = vocab.size();
    sizes.feature = features->dim();
    // Small models: the tests are about the learning, not the capacity.
    sizes.hidden = 128;
    sizes.word_embedding = 64;
    sizes.action_embedding = 16;
    speaker_examples = SpeakerExamples(episodes, *world, *features, vocab, AnswerViews::kNavigatorThenPath).value();
  }
};
const Fixture& W() {
  static Fixture* f = new Fixture();
  return *f;
}

RmmOptions SmallOptions() {
  RmmOptions o;
  o.batch = 2;
  o.iterations = 4;
  o.max_batch = 0;  // unbatched inference: bit-for-bit repeatable games
  o.speaker_max_batch = 0;
  o.val_every = 0;
  o.critic_warmup = 1;
  o.game.set_branches(2);
  o.game.set_rollouts(1);
  o.game.set_ask_every(3);
  o.game.set_max_actions(12);
  o.game.set_horizon_actions(3);
  return o;
}

absl::StatusOr<std::unique_ptr<RmmTrainer>> MakeTrainer(const RmmOptions& o, uint64_t init_seed = 5,
                                                        const std::string& nav_kind = "navigator") {
  torch::manual_seed(init_seed);
  Navigator nav(W().sizes);
  Speaker speaker(W().sizes);
  Manifest nm{nav_kind, W().sizes, "semantic", "all", "", 1, 0, "", "exchange", ""};
  Manifest sm{"speaker", W().sizes, "semantic", "", "", 1, 0, "", "", "", "navigator+path"};
  return RmmTrainer::Create(W().world, W().features, W().episodes, W().episodes, W().speaker_examples, nav, nm, speaker,
                            sm, W().vocab, o);
}

std::string TempDir(absl::string_view name) {
  const std::string dir = std::filesystem::temp_directory_path() / absl::StrCat("navchat-rmm-", name, "-", ::getpid());
  std::filesystem::remove_all(dir);
  return dir;
}

double GradNorm(const torch::Tensor& p) { return p.grad().defined() ? p.grad().norm().item<double>() : 0.0; }

TEST(RmmTest, TheRlTermAloneReachesTheDecoderAndAttention) {
  RmmOptions o = SmallOptions();
  o.game.set_rollouts(2);  // a sampled rollout beside the argmax: branches that differ in progress
  auto trainer = MakeTrainer(o);
  ASSERT_TRUE(trainer.ok()) << trainer.status();
  RmmTrainer& t = **trainer;
  const std::vector<const sim::Episode*> games = t.Games(1);
  auto records = t.Play({games[0]}, t.options().game, {t.GameSeed(1, 0)}, false);
  ASSERT_TRUE(records.ok()) << records.status();
  ASSERT_GT((*records)[0].actions_size(), 1);
  ASSERT_GT((*records)[0].branch_choices_size(), 0);
  t.navigator()->train();
  auto losses = t.Losses(*games[0], (*records)[0]);
  ASSERT_TRUE(losses.ok()) << losses.status();
  EXPECT_EQ(losses->steps, (*records)[0].actions_size());
  for (torch::Tensor& p : t.navigator()->parameters()) p.mutable_grad() = torch::Tensor();
  losses->actor.backward();
  Navigator& nav = t.navigator();
  EXPECT_GT(GradNorm(nav->decoder->weight_ih), 0) << "actor term: decoder";
  EXPECT_GT(GradNorm(nav->decoder_out->weight), 0) << "actor term: output layer";
  EXPECT_GT(GradNorm(nav->attention->linear_in->weight), 0) << "actor term: attention";
  EXPECT_GT(GradNorm(nav->attention->linear_out->weight), 0) << "actor term: attention";
  EXPECT_GT(GradNorm(nav->encoder->named_parameters()["weight_hh_l0"]), 0) << "actor term: encoder";
  // The critic learns its own head only: its loss reaches the critic, never the policy.
  auto again = t.Losses(*games[0], (*records)[0]);
  ASSERT_TRUE(again.ok());
  for (torch::Tensor& p : t.navigator()->parameters()) p.mutable_grad() = torch::Tensor();
  again->critic.backward();
  double critic_grad = 0;
  for (const torch::Tensor& p : nav->critic->parameters()) critic_grad += GradNorm(p);
  EXPECT_GT(critic_grad, 0);
  EXPECT_EQ(GradNorm(nav->decoder->weight_ih), 0);
  // The speaker's policy gradient: the first game with a branch better than its siblings.
  torch::Tensor pg;
  for (int it = 1; it <= 4 && !pg.defined(); ++it) {
    for (int k = 0; k < 2 && !pg.defined(); ++k) {
      const sim::Episode* game = t.Games(it)[k];
      auto r = t.Play({game}, t.options().game, {t.GameSeed(it, k)}, false);
      ASSERT_TRUE(r.ok()) << r.status();
      auto l = t.Losses(*game, (*r)[0]);
      ASSERT_TRUE(l.ok()) << l.status();
      pg = l->speaker_pg;
    }
  }
  ASSERT_TRUE(pg.defined()) << "no branched question with an advantage in 8 games";
  pg.backward();
  EXPECT_GT(GradNorm(t.speaker()->projection->weight), 0);
  EXPECT_GT(GradNorm(t.speaker()->lstm->named_parameters()["weight_ih_l0"]), 0);
}

TEST(RmmTest, TheReplayedTrajectoryHasThePoliciesOwnLogProbabilities) {
  // Learning replays the followed trajectory with gradients: without dropout it must be the policy
  // that played it, action for action (each exchange's chosen branch recorded its log-probabilities).
  for (const char* examples : {"exchange", ""}) {  // afresh at each exchange, or one state through the game
    RmmOptions o = SmallOptions();
    torch::manual_seed(5);
    Navigator nav(W().sizes);
    Speaker speaker(W().sizes);
    Manifest nm{"navigator", W().sizes, "semantic", "all", "", 1, 0, "", examples, ""};
    Manifest sm{"speaker", W().sizes, "semantic", "", "", 1, 0, "", "", "", "navigator+path"};
    auto trainer = RmmTrainer::Create(W().world, W().features, W().episodes, {}, W().speaker_examples, nav, nm, speaker,
                                      sm, W().vocab, o);
    ASSERT_TRUE(trainer.ok()) << trainer.status();
    RmmTrainer& t = **trainer;
    int compared = 0;
    for (int it = 1; it <= 6 && compared < 10; ++it) {
      for (int k = 0; k < 2; ++k) {
        const sim::Episode* game = t.Games(it)[k];
        auto r = t.Play({game}, o.game, {t.GameSeed(it, k)}, false);
        ASSERT_TRUE(r.ok()) << r.status();
        t.navigator()->eval();
        auto l = t.Losses(*game, (*r)[0]);
        ASSERT_TRUE(l.ok()) << l.status();
        ASSERT_EQ(static_cast<int>(l->log_probs.size()), (*r)[0].actions_size());
        for (const v1::BranchChoice& c : (*r)[0].branch_choices()) {
          const v1::Branch& b = c.branches(c.chosen());
          const int at = (*r)[0].exchanges(c.exchange()).nav_idx();
          for (int a = 0; a < c.adopted_actions(); ++a, ++compared) {
            EXPECT_NEAR(l->log_probs[at + a], b.log_probs(a), 1e-4) << examples << ": action " << at + a;
          }
        }
      }
    }
    EXPECT_GE(compared, 10) << examples;
  }
}

// Learning takes a batch's games in one pass of the navigator (histories encoded together, decoder
// steps batched); with dropout on, each game's losses and gradients must still be its own alone: its
// masks come from its seed, not from its place in the batch.
TEST(RmmTest, ABatchOfGamesLearnsWhatEachGameAloneWould) {
  RmmOptions o = SmallOptions();
  o.batch = 3;
  auto trainer = MakeTrainer(o);
  ASSERT_TRUE(trainer.ok()) << trainer.status();
  RmmTrainer& t = **trainer;
  const std::vector<const sim::Episode*> games = t.Games(1);
  const std::vector<uint64_t> seeds = {t.GameSeed(1, 0), t.GameSeed(1, 1), t.GameSeed(1, 2)};
  auto records = t.Play(games, o.game, seeds, false);
  ASSERT_TRUE(records.ok()) << records.status();
  t.navigator()->train();
  auto grads = [&](const torch::Tensor& loss) {
    for (torch::Tensor& p : t.navigator()->parameters()) p.mutable_grad() = torch::Tensor();
    loss.backward();
    std::vector<torch::Tensor> out;
    for (torch::Tensor& p : t.navigator()->parameters()) {
      out.push_back(p.grad().defined() ? p.grad().clone() : torch::zeros_like(p));
    }
    return out;
  };
  // Alone: each game its own pass; the sum of their losses and gradients.
  torch::Tensor ce_alone = torch::zeros({}), actor_alone = torch::zeros({}), critic_alone = torch::zeros({});
  std::vector<torch::Tensor> g_alone;
  for (size_t g = 0; g < games.size(); ++g) {
    auto l = t.Losses(*games[g], (*records)[g], seeds[g]);
    ASSERT_TRUE(l.ok()) << l.status();
    std::vector<torch::Tensor> gg = grads(l->ce + l->actor + l->critic);
    if (g_alone.empty()) {
      g_alone = gg;
    } else {
      for (size_t k = 0; k < gg.size(); ++k) g_alone[k] += gg[k];
    }
    ce_alone += l->ce.detach();
    actor_alone += l->actor.detach();
    critic_alone += l->critic.detach();
  }
  auto batch = t.BatchLosses(games, {&(*records)[0], &(*records)[1], &(*records)[2]}, seeds);
  ASSERT_TRUE(batch.ok()) << batch.status();
  torch::Tensor sum = torch::zeros({}), ce = torch::zeros({}), actor = torch::zeros({}), critic = torch::zeros({});
  for (const GameLosses& l : *batch) {
    sum = sum + l.ce + l.actor + l.critic;
    ce += l.ce.detach();
    actor += l.actor.detach();
    critic += l.critic.detach();
  }
  EXPECT_NEAR(ce.item<double>(), ce_alone.item<double>(), 1e-3 * std::abs(ce_alone.item<double>()) + 1e-4);
  EXPECT_NEAR(actor.item<double>(), actor_alone.item<double>(), 1e-3 * std::abs(actor_alone.item<double>()) + 1e-4);
  EXPECT_NEAR(critic.item<double>(), critic_alone.item<double>(), 1e-3 * std::abs(critic_alone.item<double>()) + 1e-4);
  const std::vector<torch::Tensor> g_batch = grads(sum);
  for (size_t k = 0; k < g_batch.size(); ++k) {
    EXPECT_TRUE(torch::allclose(g_batch[k], g_alone[k], 1e-3, 1e-5)) << "parameter " << k << ": "
                                                                      << (g_batch[k] - g_alone[k]).abs().max().item<float>();
  }
  // And the masks are drawn: another seed gives another loss.
  auto other = t.Losses(*games[0], (*records)[0], seeds[0] + 1);
  auto same = t.Losses(*games[0], (*records)[0], seeds[0]);
  ASSERT_TRUE(other.ok() && same.ok());
  EXPECT_NE(other->ce.item<double>(), same->ce.item<double>());
}

TEST(RmmTest, TheCriticsValueLossFallsOnAFixedBatch) {
  auto trainer = MakeTrainer(SmallOptions());
  ASSERT_TRUE(trainer.ok()) << trainer.status();
  RmmTrainer& t = **trainer;
  const std::vector<const sim::Episode*> games = t.Games(1);
  auto records = t.Play(games, t.options().game, {t.GameSeed(1, 0), t.GameSeed(1, 1)}, false);
  ASSERT_TRUE(records.ok()) << records.status();
  t.navigator()->eval();  // no dropout: the same batch gives the same loss
  torch::optim::Adam critic_opt(t.navigator()->critic->parameters(), torch::optim::AdamOptions(1e-3));
  auto loss = [&] {
    torch::Tensor total = torch::zeros({});
    for (size_t g = 0; g < games.size(); ++g) total = total + t.Losses(*games[g], (*records)[g]).value().critic;
    return total;
  };
  const double first = loss().item<double>();
  ASSERT_GT(first, 0);
  for (int k = 0; k < 60; ++k) {
    critic_opt.zero_grad();
    torch::Tensor l = loss();
    l.backward();
    critic_opt.step();
  }
  EXPECT_LT(loss().item<double>(), 0.5 * first);
}

TEST(RmmTest, ATinyGameSetImprovesInGoalProgress) {
  RmmOptions o = SmallOptions();
  o.batch = 4;
  o.iterations = 25;
  o.navigator_lr = 2e-3;
  o.train_speaker = false;
  o.max_batch = 64;
  o.game.set_branches(1);
  o.game.set_max_actions(20);
  o.val_games = 0;
  auto trainer = MakeTrainer(o);
  ASSERT_TRUE(trainer.ok()) << trainer.status();
  RmmTrainer& t = **trainer;
  auto before = t.Validate();
  ASSERT_TRUE(before.ok()) << before.status();
  ASSERT_TRUE(t.Run([](const RmmLog& l) {
                 std::cerr << "iteration " << l.iteration << ": play " << l.play_seconds << " s, forward "
                           << l.forward_seconds << " s, backward " << l.backward_seconds << " s, reward " << l.reward
                           << " m\n";
               }).ok());
  auto after = t.Validate();
  ASSERT_TRUE(after.ok()) << after.status();
  EXPECT_GT(*after, *before + 1.0) << "goal progress before " << *before << " m, after " << *after << " m";
}

TEST(RmmTest, AResumedRunEndsWithTheParametersOfAnUninterruptedOne) {
  RmmOptions o = SmallOptions();
  o.checkpoint_every = 2;
  o.out = TempDir("whole");
  auto whole = MakeTrainer(o);
  ASSERT_TRUE(whole.ok()) << whole.status();
  ASSERT_TRUE((*whole)->Run(nullptr).ok());

  RmmOptions first = o;
  first.out = TempDir("parts");
  first.iterations = 2;
  auto part1 = MakeTrainer(first);
  ASSERT_TRUE(part1.ok());
  ASSERT_TRUE((*part1)->Run(nullptr).ok());
  RmmOptions second = first;
  second.iterations = 4;
  second.resume = true;
  auto part2 = MakeTrainer(second, /*init_seed=*/99);  // other initial weights: the checkpoint's must win
  ASSERT_TRUE(part2.ok());
  ASSERT_TRUE((*part2)->Run(nullptr).ok());

  const std::vector<torch::Tensor> a = (*whole)->Parameters(), b = (*part2)->Parameters();
  ASSERT_EQ(a.size(), b.size());
  for (size_t k = 0; k < a.size(); ++k) EXPECT_TRUE(torch::equal(a[k], b[k])) << "parameter " << k;
  EXPECT_TRUE(std::filesystem::exists(second.out + "/speaker/model.pt"));
  EXPECT_TRUE(std::filesystem::exists(second.out + "/anchor/model.pt")) << "the anchor the run started from";
  EXPECT_TRUE(std::filesystem::exists(second.out + "/progress.jsonl"));
  // A resume with other settings is refused, naming the file.
  RmmOptions other = second;
  other.seed = 7;
  auto mismatch = MakeTrainer(other);
  ASSERT_TRUE(mismatch.ok());
  const absl::Status st = (*mismatch)->Run(nullptr);
  EXPECT_THAT(std::string(st.message()), HasSubstr("rmm.json"));
  // And so is a navigator of another make than the run's (here: one that reads the target cue).
  ModelSizes cue = W().sizes;
  cue.target_cue = true;
  Navigator cued_nav(cue);
  Speaker speaker(W().sizes);
  auto cued = RmmTrainer::Create(W().world, W().features, W().episodes, W().episodes, W().speaker_examples, cued_nav,
                                 {"navigator", cue, "semantic", "all", "", 1, 0, "", "exchange", ""}, speaker,
                                 {"speaker", W().sizes, "semantic", "", "", 1, 0, "", "", "", "navigator+path"}, W().vocab,
                                 second);
  ASSERT_TRUE(cued.ok()) << cued.status();
  const absl::Status make = (*cued)->Run(nullptr);
  EXPECT_EQ(make.code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_THAT(std::string(make.message()),
              HasSubstr("the run's navigator has hidden size 128, without the target cue; this one hidden size 128, with the target cue"));
  std::filesystem::remove_all(o.out);
  std::filesystem::remove_all(first.out);
}

// The speaker's anchor (speaker_kl): zero where the speaker is still its pretrained self, and it holds
// a speaker whose policy gradient pushes it away near that self, where the same run unanchored drifts.
TEST(RmmTest, TheKlAnchorKeepsTheSpeakerNearItsPretrainedSelf) {
  RmmOptions o = SmallOptions();
  o.iterations = 4;
  o.game.set_rollouts(2);           // branches that differ in progress: advantages for the speaker
  o.speaker_lr = 1e-3;
  o.weights.speaker_ce = 0;         // nothing but the reward and the anchor moves the speaker
  o.weights.speaker_pg = 1;
  o.weights.speaker_kl = 10;
  torch::manual_seed(5);
  Navigator unused(W().sizes);
  Speaker pretrained(W().sizes);    // MakeTrainer's speaker, drawn from the same seed after its navigator
  std::vector<const SpeakerExample*> text;
  for (const SpeakerExample& e : W().speaker_examples) text.push_back(&e);
  auto drift = [&](RmmTrainer& t) {
    t.speaker()->eval();
    return SpeakerKl(t.speaker(), pretrained, text).item<double>();
  };
  auto anchored = MakeTrainer(o);
  ASSERT_TRUE(anchored.ok()) << anchored.status();
  RmmTrainer& t = **anchored;
  EXPECT_LT(drift(t), 1e-6) << "the trainer's speaker is the pretrained one";
  // A played game's anchor: zero while the weights are the pretrained ones, in training mode too (it
  // compares the speaker as it speaks, without dropout), and the speaker is left in the mode it was in.
  const sim::Episode* game = t.Games(1)[0];
  auto r = t.Play({game}, o.game, {t.GameSeed(1, 0)}, false);
  ASSERT_TRUE(r.ok()) << r.status();
  ASSERT_GT((*r)[0].exchanges_size(), 0);
  t.speaker()->train();
  auto l = t.Losses(*game, (*r)[0]);
  EXPECT_TRUE(t.speaker()->is_training());
  ASSERT_TRUE(l.ok()) << l.status();
  ASSERT_TRUE(l->speaker_kl.defined());
  EXPECT_NEAR(l->speaker_kl.item<double>(), 0, 1e-6);
  double kl_total = 0;
  int logged = 0;
  ASSERT_TRUE(t.Run([&](const RmmLog& log) {
                 kl_total += log.speaker_kl;
                 ++logged;
               }).ok());
  EXPECT_EQ(logged, o.iterations);
  EXPECT_GT(kl_total, 0) << "the log carries the anchor's term";
  RmmOptions loose = o;
  loose.weights.speaker_kl = 0;
  auto unanchored = MakeTrainer(loose);
  ASSERT_TRUE(unanchored.ok()) << unanchored.status();
  ASSERT_TRUE((*unanchored)->Run(nullptr).ok());
  const double held = drift(t), drifted = drift(**unanchored);
  std::cerr << "KL from the pretrained speaker a word: anchored " << held << ", unanchored " << drifted << "\n";
  EXPECT_GT(drifted, 0.01) << "the policy gradient alone moves the speaker";
  EXPECT_LT(held, 0.5 * drifted) << "anchored " << held << ", unanchored " << drifted;
  // A negative weight is refused.
  o.weights.speaker_kl = -1;
  EXPECT_FALSE(MakeTrainer(o).ok());
}

// Every validation logs the speaker's language beside the GP: the games' own words, the speaker at the
// identical states of the validation games' exchanges, and against held-out dialogues — each figure
// what the speaker says there at that moment's weights.
TEST(RmmTest, ValidationsLogTheSpeakersLanguage) {
  RmmOptions o = SmallOptions();
  o.iterations = 2;
  o.val_every = 2;
  o.val_games = 0;
  o.weights.speaker_kl = 0.5;
  o.out = TempDir("language");
  auto trainer = MakeTrainer(o);
  ASSERT_TRUE(trainer.ok()) << trainer.status();
  RmmTrainer& t = **trainer;
  LanguageValidation language;
  language.identical = W().speaker_examples;
  language.human.assign(W().speaker_examples.begin(), W().speaker_examples.begin() + 4);
  t.SetLanguageValidation(language);
  auto v = t.ValidateAll();
  ASSERT_TRUE(v.ok()) << v.status();
  std::map<std::string, double> at;
  for (const auto& [name, value] : v->language) at[name] = value;
  for (const char* name : {"val_vocabulary", "val_distinct_1", "val_distinct_2", "val_distinct_answers_a_game",
                           "val_distinct_questions_a_game", "val_bleu_answers", "val_bleu_questions",
                           "val_direction_accuracy", "val_identical_vocabulary", "val_human_bleu_answers",
                           "val_human_bleu_questions"}) {
    EXPECT_TRUE(at.count(name)) << name;
  }
  EXPECT_GT(at["val_vocabulary"], 0);
  EXPECT_GT(at["val_distinct_answers_a_game"], 0);
  EXPECT_LE(at["val_distinct_answers_a_game"], 1);
  const SpeakerBleuResult same = SpeakerBleu(t.speaker(), W().vocab, W().speaker_examples);
  EXPECT_DOUBLE_EQ(at["val_bleu_answers"], 100 * same.answers);
  EXPECT_DOUBLE_EQ(at["val_identical_vocabulary"], same.answer_scores.vocabulary + same.question_scores.vocabulary);
  ASSERT_TRUE(t.Run(nullptr).ok());
  std::ifstream in(o.out + "/progress.jsonl");
  std::vector<nlohmann::json> lines;
  for (std::string line; std::getline(in, line);) lines.push_back(nlohmann::json::parse(line));
  ASSERT_EQ(lines.size(), 3u);  // iteration 0 (the pretrained pair), 1, 2
  EXPECT_EQ(lines[0]["iteration"], 0);
  EXPECT_DOUBLE_EQ(lines[0]["val_bleu_answers"].get<double>(), 100 * same.answers);
  EXPECT_FALSE(lines[1].contains("val_vocabulary")) << "iteration 1 is not a validation";
  EXPECT_TRUE(lines[2].contains("val_human_bleu_answers"));
  EXPECT_TRUE(lines[2].contains("speaker_kl"));
  const SpeakerBleuResult after = SpeakerBleu(t.speaker(), W().vocab, W().speaker_examples);
  EXPECT_DOUBLE_EQ(lines[2]["val_bleu_answers"].get<double>(), 100 * after.answers);
  std::filesystem::remove_all(o.out);
}

TEST(RmmTest, DataAugmentationTurnsAPlayedGameIntoExamplesAndMixesTheLosses) {
  RmmOptions o = SmallOptions();
  o.game.set_branches(1);
  o.game.set_rollouts(3);  // the baseline's: the best of three rollouts at each question
  auto trainer = MakeTrainer(o);
  ASSERT_TRUE(trainer.ok()) << trainer.status();
  RmmTrainer& t = **trainer;
  const sim::Episode* game = t.Games(1)[0];
  auto r = t.Play({game}, o.game, {7}, false);
  ASSERT_TRUE(r.ok()) << r.status();
  auto examples = t.Examples(*game, (*r)[0]);
  ASSERT_TRUE(examples.ok()) << examples.status();
  ASSERT_EQ(static_cast<int>(examples->size()), (*r)[0].exchanges_size());
  ASSERT_FALSE(examples->empty());
  for (size_t e = 0; e < examples->size(); ++e) {
    const NavExample& x = (*examples)[e];
    const v1::Observation& at = (*r)[0].trajectory((*r)[0].exchanges(static_cast<int>(e)).nav_idx());
    EXPECT_EQ(x.scene->viewpoint(x.start).id, at.viewpoint()) << "example " << e << " starts where it was asked";
    EXPECT_EQ(x.goal, game->goal.end_viewpoints);
    EXPECT_EQ(x.history.size(), static_cast<size_t>(kHistoryLength));
  }
  // Later examples hold more of the dialogue.
  auto real = [](const NavExample& x) { return std::count_if(x.history.begin(), x.history.end(), [](int64_t id) { return id != 0; }); };
  if (examples->size() > 1) EXPECT_GE(real(examples->back()), real(examples->front()));
  const std::vector<NavExample> original =
      NavigatorExamples(W().episodes, *W().world, W().vocab, History::kAllQa, ExampleStarts::kExchange);
  TrainOptions train;
  train.iterations = 3;
  train.batch = 2;
  train.log_every = 3;
  train.out = TempDir("da");
  EXPECT_FALSE(TrainNavigatorMixed(t.navigator(), W().vocab, *W().features, *examples, original, 1.5, train,
                                   History::kAllQa, nullptr)
                   .ok());
  std::vector<TrainLog> logs;
  auto loss = TrainNavigatorMixed(t.navigator(), W().vocab, *W().features, *examples, original, 0.1, train,
                                  History::kAllQa, [&](const TrainLog& l) { logs.push_back(l); });
  ASSERT_TRUE(loss.ok()) << loss.status();
  EXPECT_TRUE(std::isfinite(*loss));
  ASSERT_EQ(logs.size(), 1u);
  EXPECT_TRUE(std::filesystem::exists(train.out + "/manifest.json"));
  std::filesystem::remove_all(train.out);
}

TEST(RmmTest, CheckpointsOfTheWrongKindAreRefusedBeforeTraining) {
  auto wrong = MakeTrainer(SmallOptions(), 5, "speaker");
  ASSERT_FALSE(wrong.ok());
  EXPECT_THAT(std::string(wrong.status().message()), HasSubstr("navigator: a speaker checkpoint"));
  ModelSizes other = W().sizes;
  other.feature += 1;
  Navigator nav(other);
  Speaker speaker(W().sizes);
  auto sizes = RmmTrainer::Create(W().world, W().features, W().episodes, {}, W().speaker_examples, nav,
                                  {"navigator", other, "semantic", "all"}, speaker,
                                  {"speaker", W().sizes, "semantic", "", "", 1, 0, "", "", "", "path"}, W().vocab,
                                  SmallOptions());
  ASSERT_FALSE(sizes.ok());
  EXPECT_THAT(std::string(sizes.status().message()), HasSubstr("-d features"));
}

// Two ranks of navchat-train on loopback (c10d TCPStore + Gloo) against one process on the combined
// batch: the same parameters after 3 iterations.
int FreePort() {
  const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  ::bind(fd, reinterpret_cast<sockaddr*>(&a), sizeof(a));
  socklen_t n = sizeof(a);
  ::getsockname(fd, reinterpret_cast<sockaddr*>(&a), &n);
  ::close(fd);
  return ntohs(a.sin_port);
}

TEST(RmmTest, TwoDataParallelRanksEqualOneProcessOnTheCombinedBatch) {
  const std::string dir = TempDir("dp");
  ASSERT_TRUE(sim::WriteGeneratedWorld(W().gen, dir + "/data").ok());
  const Manifest nm{"navigator", W().sizes, "semantic", "all", "", 1, 0, "", "exchange", ""};
  const Manifest sm{"speaker", W().sizes, "semantic", "", "", 1, 0, "", "", "", "navigator+path"};
  torch::manual_seed(8);
  Navigator nav(W().sizes);
  Speaker speaker(W().sizes);
  ASSERT_TRUE(SaveCheckpoint(dir + "/nav", *nav, nullptr, W().vocab, nm).ok());
  ASSERT_TRUE(SaveCheckpoint(dir + "/speaker", *speaker, nullptr, W().vocab, sm).ok());
  const std::string common = absl::StrCat(NAVCHAT_TRAIN, " rmm --data ", dir, "/data --navigator ", dir, "/nav --speaker ",
                                          dir, "/speaker --iterations 3 --batch 4 --branches 2 --rollouts 1 --max-actions 10 "
                                          "--ask-every 3 --max-batch 0 --speaker-max-batch 0 --val-every 0 --checkpoint-every 3");
  const std::string env = "OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 ";
  ASSERT_EQ(std::system((env + common + " --out " + dir + "/one > " + dir + "/one.log 2>&1").c_str()), 0)
      << dir << "/one.log";
  const int port = FreePort();
  const std::string ranks = absl::StrCat(env, "MASTER_ADDR=127.0.0.1 MASTER_PORT=", port, " WORLD_SIZE=2 ");
  const std::string both = absl::StrCat("(RANK=1 ", ranks, common, " --out ", dir, "/rank1 > ", dir, "/rank1.log 2>&1 & ",
                                        "RANK=0 ", ranks, common, " --out ", dir, "/two > ", dir, "/rank0.log 2>&1; r0=$?; ",
                                        "wait $!; r1=$?; exit $((r0 + r1)))");
  ASSERT_EQ(std::system(("bash -c '" + both + "'").c_str()), 0) << dir << "/rank0.log, rank1.log";
  EXPECT_FALSE(std::filesystem::exists(dir + "/rank1/manifest.json")) << "rank 1 writes no checkpoint";
  Navigator a(W().sizes), b(W().sizes);
  Speaker sa(W().sizes), sb(W().sizes);
  ASSERT_TRUE(LoadWeights(dir + "/one", *a).ok());
  ASSERT_TRUE(LoadWeights(dir + "/two", *b).ok());
  ASSERT_TRUE(LoadWeights(dir + "/one/speaker", *sa).ok());
  ASSERT_TRUE(LoadWeights(dir + "/two/speaker", *sb).ok());
  const std::vector<torch::Tensor> pa = a->parameters(), pb = b->parameters(), qa = sa->parameters(), qb = sb->parameters();
  double moved = 0;
  for (size_t k = 0; k < pa.size(); ++k) {
    EXPECT_TRUE(torch::allclose(pa[k], pb[k], 0, 1e-5)) << "navigator parameter " << k;
    moved += (pa[k] - nav->parameters()[k]).abs().max().item<double>();
  }
  for (size_t k = 0; k < qa.size(); ++k) EXPECT_TRUE(torch::allclose(qa[k], qb[k], 0, 1e-5)) << "speaker parameter " << k;
  EXPECT_GT(moved, 0) << "training changed nothing";
  // A rank whose store is not there fails, naming it, before training.
  const std::string lonely = absl::StrCat(env, "MASTER_ADDR=127.0.0.1 MASTER_PORT=", FreePort(),
                                          " WORLD_SIZE=2 RANK=1 timeout 120 ", common, " --rendezvous-timeout 3 --out ", dir, "/x > ", dir,
                                          "/lonely.log 2>&1");
  EXPECT_NE(std::system(lonely.c_str()), 0);
  std::ifstream log(dir + "/lonely.log");
  const std::string text((std::istreambuf_iterator<char>(log)), std::istreambuf_iterator<char>());
  EXPECT_THAT(text, HasSubstr("cannot reach the store at 127.0.0.1:"));
  std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace navchat::agents
