// The learned agents: parameter counts against the reference's, a training run that overfits 20
// examples, save -> load giving identical outputs, and speaker decoding.
#include <filesystem>
#include <numbers>
#include <set>
#include <span>
#include <thread>

#include <unistd.h>

#include "absl/strings/str_cat.h"
#include "agents/models.h"
#include "agents/speaker_batcher.h"
#include "agents/training.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "nlohmann/json.hpp"
#include "simulator/catalogue.h"
#include "simulator/house_gen.h"
#include "simulator/json_util.h"
#include "simulator/metrics.h"
#include "simulator/planner.h"

namespace navchat::agents {
namespace {

int64_t Count(std::initializer_list<const torch::nn::Module*> modules) {
  int64_t n = 0;
  for (const torch::nn::Module* m : modules) n += ParameterCount(*m);
  return n;
}

// The reference's checksums (brief §4) at its sizes: vocabulary 1127, ResNet features 2048.
TEST(ModelsTest, ParameterCountsAreTheReferences) {
  ModelSizes sizes;
  Navigator nav(sizes);
  EXPECT_EQ(Count({nav->embedding.get(), nav->encoder.get(), nav->encoder_to_decoder.get()}), 2128128);
  EXPECT_EQ(Count({nav->action_embedding.get(), nav->decoder.get(), nav->attention.get(), nav->decoder_out.get()}), 6102278);
  EXPECT_EQ(ParameterCount(*nav->critic), 263169);
  EXPECT_EQ(ParameterCount(*nav), 2128128 + 6102278 + 263169);
  Speaker speaker(sizes);
  EXPECT_EQ(Count({speaker->lstm.get(), speaker->attention_layer.get(), speaker->post_lstm.get()}), 8658944);
  // The reference's decoder has 3,295,848 with an unused 65,793-parameter baseline head left out here.
  EXPECT_EQ(Count({speaker->embedding.get(), speaker->decoder.get(), speaker->decoder_attention.get(),
                   speaker->projection.get()}),
            3295848 - 65793);
}

struct Fixture {
  sim::GeneratedWorld gen = sim::GenerateWorld({.houses = 6, .seed = 11}).value();
  std::shared_ptr<const sim::World> world = sim::LoadWorldFromFiles(gen.files).value();
  std::vector<sim::Episode> episodes;
  std::unique_ptr<sim::FeatureStore> features = sim::FeatureStore::Semantic(world);
  Vocab vocab = Vocab::Build({}, {}, 1);
  Fixture() {
    episodes = sim::GeneratedEpisodes(gen, *world).value();
    vocab = BuildVocab(episodes, 1);
  }
  ModelSizes Sizes() const {
    ModelSizes s;
    s.vocab = vocab.size();
    s.feature = features->dim();
    return s;
  }
};

Fixture& F() {
  static Fixture* f = new Fixture();
  return *f;
}

// Random histories [lengths.size(), L], row b's first lengths[b] ids in [1, vocab), then padding.
torch::Tensor PaddedHistories(std::span<const int64_t> lengths, int64_t L, int64_t vocab) {
  torch::Tensor history = torch::zeros({static_cast<int64_t>(lengths.size()), L}, torch::kInt64);
  for (size_t b = 0; b < lengths.size(); ++b) {
    history[static_cast<int64_t>(b)].slice(0, 0, lengths[b]).copy_(torch::randint(1, vocab, {lengths[b]}, torch::kInt64));
  }
  return history;
}

// T random speaker views of D features, each view's img then can drawn.
void RandomViews(int T, int64_t D, std::vector<std::vector<float>>* img, std::vector<std::vector<float>>* can) {
  for (int t = 0; t < T; ++t) {
    const torch::Tensor a = torch::rand({D}), b = torch::rand({D});
    img->emplace_back(a.data_ptr<float>(), a.data_ptr<float>() + D);
    can->emplace_back(b.data_ptr<float>(), b.data_ptr<float>() + D);
  }
}

// 20 episodes, full-size model (dropout 0.1: this is about fitting), teacher forcing, lr 2e-3: the
// summed per-episode loss must fall from about 30 (ln 6 per step over ~17 steps) to below 3.
TEST(ModelsTest, TheNavigatorOverfitsTwentyEpisodes) {
  std::vector<NavExample> all =
      NavigatorExamples(F().episodes, *F().world, F().vocab, History::kAllQa, ExampleStarts::kGame);
  ASSERT_GE(all.size(), 20u);
  all.resize(20);
  ModelSizes sizes = F().Sizes();
  sizes.dropout = 0.1;
  torch::manual_seed(1);
  Navigator model(sizes);
  TrainOptions o;
  o.iterations = 100;
  o.batch = 20;
  o.learning_rate = 2e-3;
  o.weight_decay = 0;
  o.feedback = Feedback::kTeacher;
  o.log_every = 25;
  std::vector<double> losses;
  auto final_loss = TrainNavigator(model, F().vocab, *F().features, all, o, History::kAllQa,
                                   [&](const TrainLog& l) { losses.push_back(l.loss); });
  ASSERT_TRUE(final_loss.ok()) << final_loss.status();
  ASSERT_FALSE(losses.empty());
  EXPECT_GT(losses.front(), 10.0);
  EXPECT_LT(*final_loss, 3.0) << "losses: " << ::testing::PrintToString(losses);
  // Greedy, without dropout, it now walks most of them to the goal room (14-16 in runs here; BLAS
  // threads make the last digits of a run vary).
  model->eval();
  torch::NoGradGuard no_grad;
  std::vector<const NavExample*> batch;
  for (const NavExample& e : all) batch.push_back(&e);
  RolloutResult r = Rollout(model, *F().features, batch, Feedback::kArgmax, 80, false);
  int reached = 0;
  for (size_t b = 0; b < batch.size(); ++b) {
    reached += std::find(batch[b]->goal.begin(), batch[b]->goal.end(), r.trajectories[b].back()) != batch[b]->goal.end();
  }
  EXPECT_GE(reached, 12);
}

TEST(ModelsTest, SaveThenLoadGivesIdenticalOutputs) {
  const std::string dir = std::filesystem::temp_directory_path() / absl::StrCat("navchat-ckpt-", ::getpid());
  std::vector<NavExample> all = NavigatorExamples(F().episodes, *F().world, F().vocab, History::kTarget);
  all.resize(4);
  torch::manual_seed(3);
  Navigator a(F().Sizes());
  Manifest m{"navigator", F().Sizes(), F().features->kind(), "target", "test", 3, 0, "", "exchange", "init-dir",
             "navigator+path"};
  ASSERT_TRUE(SaveCheckpoint(dir, *a, nullptr, F().vocab, m).ok());
  auto manifest = ReadManifest(dir);
  ASSERT_TRUE(manifest.ok()) << manifest.status();
  EXPECT_EQ(manifest->sizes.feature, F().features->dim());
  EXPECT_EQ(manifest->feature_kind, "semantic");
  EXPECT_EQ(manifest->examples, "exchange");
  EXPECT_EQ(manifest->init, "init-dir");
  EXPECT_EQ(manifest->answer_views, "navigator+path");
  torch::manual_seed(99);
  Navigator b(manifest->sizes);
  ASSERT_TRUE(LoadWeights(dir, *b).ok());
  auto loaded_vocab = Vocab::Load(dir + "/vocab.txt");
  ASSERT_TRUE(loaded_vocab.ok());
  EXPECT_EQ(loaded_vocab->tokens(), F().vocab.tokens());
  a->eval();
  b->eval();
  torch::NoGradGuard no_grad;
  std::vector<const NavExample*> batch;
  for (const NavExample& e : all) batch.push_back(&e);
  RolloutResult ra = Rollout(a, *F().features, batch, Feedback::kArgmax, 20, true);
  RolloutResult rb = Rollout(b, *F().features, batch, Feedback::kArgmax, 20, true);
  EXPECT_EQ(ra.trajectories, rb.trajectories);
  EXPECT_EQ(ra.loss.item<double>(), rb.loss.item<double>());
  // A different initialisation would differ.
  Navigator c(manifest->sizes);
  c->eval();
  RolloutResult rc = Rollout(c, *F().features, batch, Feedback::kArgmax, 20, true);
  EXPECT_NE(ra.loss.item<double>(), rc.loss.item<double>());
  EXPECT_EQ(LoadWeights(dir + "-missing", *b).code(), absl::StatusCode::kInvalidArgument);
  std::filesystem::remove_all(dir);
}

// The target cue, from the viewpoint's own semantic features: the least over its level views of the
// target's object field is 0.5 or more exactly where the target is in the room the navigator stands in;
// the view features before it are the store's. A cue navigator saves, loads and rolls out with it.
TEST(ModelsTest, TheTargetCueSaysWhetherTheTargetIsInTheRoomTheNavigatorStandsIn) {
  ModelSizes sizes = F().Sizes();
  sizes.target_cue = true;
  const int64_t D = F().features->dim(), W = NavigatorInputWidth(sizes);
  ASSERT_EQ(W, D + kTargetCue);
  int in_room = 0, elsewhere = 0;
  for (const sim::Episode& ep : F().episodes) {
    const sim::Scene& scene = *F().world->Find(ep.view.scan);
    const int target = TargetObject(ep.view.target);
    ASSERT_GE(target, 0) << ep.view.target;
    std::set<int> rooms;
    for (const sim::ObjectPlacement& o : scene.objects()) {
      if (o.category == ep.view.target) rooms.insert(o.rooms.begin(), o.rooms.end());
    }
    for (int v = 0; v < scene.num_viewpoints(); ++v) {
      if (!scene.viewpoint(v).included || scene.viewpoint(v).room < 0) continue;
      const sim::NavState s = sim::NavState::Start(&scene, v, 1.0).value();
      std::vector<float> in(static_cast<size_t>(W));
      NavigatorInput(sizes, *F().features, s, target, in.data());
      const std::span<const float> row = F().features->Get(scene.scan(), scene.viewpoint(v).id).value();
      ASSERT_TRUE(std::equal(in.begin(), in.begin() + D, row.begin() + static_cast<size_t>(s.view_index()) * D));
      const float least = in[D], ahead = in[D + 1], most = in[D + 2];
      EXPECT_EQ(ahead, row[static_cast<size_t>(s.view_index()) * D + sim::Semantic().objects + target]);
      EXPECT_LE(least, ahead);
      EXPECT_LE(ahead, most);
      if (rooms.contains(scene.viewpoint(v).room)) {
        EXPECT_GE(least, 0.5f) << ep.view.scan << " " << scene.viewpoint(v).id << " " << ep.view.target;
        ++in_room;
      } else {
        EXPECT_LT(least, 0.5f) << ep.view.scan << " " << scene.viewpoint(v).id << " " << ep.view.target;
        ++elsewhere;
      }
    }
    std::vector<float> none(static_cast<size_t>(W));
    NavigatorInput(sizes, *F().features, sim::NavState::Start(&scene, ep.view.start_viewpoint, 0).value(), -1, none.data());
    EXPECT_EQ(none[D] + none[D + 1] + none[D + 2], 0.0f) << "a target outside the catalogue: no cue";
  }
  EXPECT_GT(in_room, 0);
  EXPECT_GT(elsewhere, in_room);

  const std::string dir = std::filesystem::temp_directory_path() / absl::StrCat("navchat-cue-", ::getpid());
  torch::manual_seed(5);
  Navigator a(sizes);
  Manifest m{"navigator", sizes, F().features->kind(), "all", "test", 5, 0, "", "exchange"};
  ASSERT_TRUE(SaveCheckpoint(dir, *a, nullptr, F().vocab, m).ok());
  absl::StatusOr<Manifest> read = ReadManifest(dir);
  ASSERT_TRUE(read.ok()) << read.status();
  EXPECT_TRUE(read->sizes.target_cue);
  Navigator b(read->sizes);
  ASSERT_TRUE(LoadWeights(dir, *b).ok());
  std::vector<NavExample> all = NavigatorExamples(F().episodes, *F().world, F().vocab, History::kAllQa);
  all.resize(4);
  std::vector<const NavExample*> batch;
  for (const NavExample& e : all) {
    const std::string id = e.id.substr(0, e.id.find('#'));
    const auto ep = std::find_if(F().episodes.begin(), F().episodes.end(), [&](const sim::Episode& x) { return x.view.id == id; });
    ASSERT_NE(ep, F().episodes.end()) << e.id;
    EXPECT_EQ(e.target_object, sim::ObjectIndex(ep->view.target)) << e.id;
    batch.push_back(&e);
  }
  a->eval();
  b->eval();
  torch::NoGradGuard no_grad;
  const double loss = Rollout(a, *F().features, batch, Feedback::kArgmax, 20, true).loss.item<double>();
  EXPECT_EQ(loss, Rollout(b, *F().features, batch, Feedback::kArgmax, 20, true).loss.item<double>());
  // The navigator reads it: in a room that holds the target, a step from the same state gives other
  // logits with the cue than with a zero one (a target outside the catalogue).
  const sim::Episode& ep = F().episodes.front();
  const sim::Scene& scene = *F().world->Find(ep.view.scan);
  const int goal = ep.goal.end_viewpoints.front();
  const sim::NavState there = sim::NavState::Start(&scene, goal, 0).value();
  torch::Tensor seen = torch::empty({1, W}), unseen = torch::empty({1, W});
  NavigatorInput(sizes, *F().features, there, TargetObject(ep.view.target), seen.data_ptr<float>());
  NavigatorInput(sizes, *F().features, there, -1, unseen.data_ptr<float>());
  ASSERT_GE(seen[0][D].item<float>(), 0.5f) << "the goal room holds the target";
  const torch::Tensor history = torch::tensor(all.front().history, torch::kInt64).unsqueeze(0);
  NavigatorState s1 = a->Encode(history), s2 = a->Encode(history);
  const torch::Tensor prev = torch::full({1}, kStartAction, torch::kInt64);
  EXPECT_FALSE(torch::allclose(a->Step(s1, prev, seen), a->Step(s2, prev, unseen)));
  // A manifest from before the cue (no target_cue) reads as off, and such a navigator reads the view alone.
  const std::string text = sim::json::ReadFile(dir + "/manifest.json").value();
  nlohmann::json j = nlohmann::json::parse(text);
  j["sizes"].erase("target_cue");
  ASSERT_TRUE(sim::WriteFileAtomically(dir + "/manifest.json", j.dump()).ok());
  absl::StatusOr<Manifest> old = ReadManifest(dir);
  ASSERT_TRUE(old.ok()) << old.status();
  EXPECT_FALSE(old->sizes.target_cue);
  EXPECT_EQ(NavigatorInputWidth(old->sizes), D);
  std::filesystem::remove_all(dir);

  const std::string tsv = dir + ".tsv";
  ASSERT_TRUE(sim::WriteFeatureTsv(tsv, {{"s", "v", std::vector<float>(sim::kNumViews * 4, 0.0f)}}).ok());
  const std::unique_ptr<sim::FeatureStore> tsv_store = sim::FeatureStore::ReadTsv(tsv).value();
  const absl::Status st = CheckTargetCue(sizes, *tsv_store);
  EXPECT_EQ(st.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(st.message(), ::testing::HasSubstr("semantic features' object fields; these are tsv:"));
  EXPECT_TRUE(CheckTargetCue(sizes, *F().features).ok());
  EXPECT_TRUE(CheckTargetCue(F().Sizes(), *tsv_store).ok()) << "without the cue any features do";
  std::filesystem::remove(tsv);
}

// What a game shows the navigator: at exchange j, the dialogue up to and including it under the condition,
// from where question j was asked, facing along the hop that led there; the teacher's goal always.
TEST(ModelsTest, ExchangeExamplesStartWhereEachQuestionWasAskedWithTheDialogueSoFar) {
  for (History h : {History::kTarget, History::kLastQa, History::kAllQa}) {
    const std::vector<NavExample> ex = NavigatorExamples(F().episodes, *F().world, F().vocab, h);
    const std::vector<NavExample> games = NavigatorExamples(F().episodes, *F().world, F().vocab, h, ExampleStarts::kGame);
    ASSERT_EQ(games.size(), F().episodes.size());
    size_t at = 0;
    int mid_path = 0;
    for (size_t g = 0; g < F().episodes.size(); ++g) {
      const sim::Episode& ep = F().episodes[g];
      const std::vector<Turn> dialogue = EpisodeDialogue(ep);
      const std::vector<int> whole = F().vocab.EncodeHistory(dialogue, ep.view.target, h);
      EXPECT_EQ(games[g].history, std::vector<int64_t>(whole.begin(), whole.end()));
      EXPECT_EQ(games[g].start, ep.view.start_viewpoint);
      const sim::Scene& scene = *F().world->Find(ep.view.scan);
      const std::vector<sim::DialogTurn>& turns = ep.goal.reference_dialog;
      ASSERT_GE(turns.size(), 2u);
      for (size_t k = 0; k + 1 < turns.size(); k += 2, ++at) {
        ASSERT_EQ(turns[k].speaker, sim::Speaker::kNavigator);
        ASSERT_LT(at, ex.size());
        const NavExample& e = ex[at];
        EXPECT_EQ(e.id, absl::StrCat(ep.view.id, "#", k / 2));
        const std::vector<int> so_far =
            F().vocab.EncodeHistory(std::span<const Turn>(dialogue).first(k + 2), ep.view.target, h);
        EXPECT_EQ(e.history, std::vector<int64_t>(so_far.begin(), so_far.end())) << e.id;
        const int idx = turns[k].nav_idx;
        EXPECT_EQ(e.start, ep.goal.player_path[idx]) << e.id;
        if (idx > 0) {
          ++mid_path;
          EXPECT_DOUBLE_EQ(e.heading, sim::HeadingTo(scene, ep.goal.player_path[idx - 1], e.start)) << e.id;
        } else {
          EXPECT_DOUBLE_EQ(e.heading, ep.view.start_heading);
        }
        EXPECT_EQ(e.goal, ep.goal.end_viewpoints);
      }
    }
    EXPECT_EQ(at, ex.size());
    EXPECT_GT(mid_path, 0);
    if (h == History::kAllQa) {  // the last exchange's history is the whole dialogue; the first's is not
      EXPECT_NE(ex.front().history, games.front().history);
    }
  }
  EXPECT_EQ(ParseExampleStarts("exchange").value(), ExampleStarts::kExchange);
  EXPECT_EQ(ParseExampleStarts("episode").status().code(), absl::StatusCode::kInvalidArgument);
}

TEST(ModelsTest, TheGuideSeesWhereTheNavigatorFacesBeforeThePath) {
  const sim::Episode& ep = F().episodes.front();
  const sim::Scene& scene = *F().world->Find(ep.view.scan);
  const std::vector<int> path = sim::PlannerPath(scene, ep.view.start_viewpoint, ep.goal.end_viewpoints);
  ASSERT_GE(path.size(), 2u);
  std::vector<std::vector<float>> img, can, path_img, path_can, turned_img, turned_can;
  SpeakerViews(*F().features, scene, path, 0.0, &path_img, &path_can);
  GuideViews(*F().features, scene, path, 0.0, AnswerViews::kPath, &img, &can);
  EXPECT_EQ(img, path_img);
  EXPECT_EQ(can, path_can);
  // With the navigator's view: one element more in front, paired with the view toward the next node;
  // the path's own views follow unchanged.
  const double heading = 0.0, behind = std::numbers::pi;
  GuideViews(*F().features, scene, path, heading, AnswerViews::kNavigatorThenPath, &img, &can);
  ASSERT_EQ(img.size(), path.size() + 1);
  EXPECT_EQ(can[0], path_img[0]);
  EXPECT_EQ(std::vector(img.begin() + 1, img.end()), path_img);
  EXPECT_EQ(std::vector(can.begin() + 1, can.end()), path_can);
  // Facing the other way changes the first view (and the path's last, which faces the heading given),
  // not the views along the path.
  GuideViews(*F().features, scene, path, behind, AnswerViews::kNavigatorThenPath, &turned_img, &turned_can);
  EXPECT_NE(turned_img[0], img[0]);
  EXPECT_EQ(std::vector(turned_img.begin() + 1, turned_img.end() - 1), std::vector(path_img.begin(), path_img.end() - 1));
  EXPECT_EQ(turned_can, can);
  // Relative: the same views with their headings turned by the navigator's; its own view faces 0.
  const int a = sim::Semantic().angles;
  GuideViews(*F().features, scene, path, 1.0, AnswerViews::kNavigatorThenPath, &img, &can);
  GuideViews(*F().features, scene, path, 1.0, AnswerViews::kRelative, &turned_img, &turned_can);
  ASSERT_EQ(turned_img.size(), img.size());
  EXPECT_NEAR(turned_img[0][a], 0.0, 0.2);  // the view's heading is the nearest of 12, within 15 degrees
  EXPECT_GT(turned_img[0][a + 1], 0.96);
  for (size_t k = 0; k < img.size(); ++k) {
    const double h = std::atan2(img[k][a], img[k][a + 1]), rel = std::atan2(turned_img[k][a], turned_img[k][a + 1]);
    EXPECT_NEAR(std::remainder(h - 1.0 - rel, 2 * std::numbers::pi), 0.0, 1e-5) << k;
    for (int d = 0; d < F().features->dim(); ++d) {
      if (d != a && d != a + 1) EXPECT_EQ(turned_img[k][d], img[k][d]);
    }
  }
  EXPECT_TRUE(CheckAnswerViews(AnswerViews::kRelative, *F().features).ok());
  EXPECT_EQ(AnswerViewsName(ParseAnswerViews("relative").value()), "relative");
  EXPECT_EQ(ParseAnswerViews("").value(), AnswerViews::kPath);
  EXPECT_EQ(AnswerViewsName(ParseAnswerViews("navigator+path").value()), "navigator+path");
  EXPECT_EQ(ParseAnswerViews("heading").status().code(), absl::StatusCode::kInvalidArgument);
}

// Generation in eval mode encodes the shared views once and reads the prefix in one LSTM pass: the
// same decodes as every row through the encoder and the prefix word by word.
TEST(ModelsTest, SpeakerRowsShareTheirEncodingAndPrefix) {
  torch::manual_seed(3);
  Speaker model(F().Sizes());
  model->eval();
  const int64_t D = F().Sizes().feature;
  std::vector<std::vector<float>> img, can;
  RandomViews(5, D, &img, &can);
  const std::vector<int64_t> prefix = {3, 7, 11, 5, 9, 4, 12, 6};
  for (const auto& [n, temperature] : std::vector<std::pair<int, double>>{{1, 0.0}, {3, 0.0}, {3, 0.6}, {9, 1.0}}) {
    torch::Generator r1 = at::detail::createCPUGenerator(11), r2 = at::detail::createCPUGenerator(11);
    const auto shared = SpeakerGenerate(model, img, can, prefix, n, temperature, 12, &r1, temperature > 0);
    const auto rows = SpeakerGenerate(model, img, can, prefix, n, temperature, 12, &r2, temperature > 0, /*per_row=*/true);
    ASSERT_EQ(shared.size(), static_cast<size_t>(n));
    ASSERT_EQ(rows.size(), static_cast<size_t>(n));
    for (int k = 0; k < n; ++k) {
      EXPECT_EQ(shared[k].words, rows[k].words) << "n " << n << ", temperature " << temperature << ", row " << k;
      EXPECT_NEAR(shared[k].log_prob, rows[k].log_prob, 1e-4) << "n " << n << ", row " << k;
      EXPECT_FALSE(rows[k].words.empty());
    }
  }
  EXPECT_THROW(SpeakerGenerate(model, img, can, {}, 1, 0.0, 12), std::invalid_argument);
}

// Concurrent calls through one speaker batcher — contexts of different lengths, different prefixes,
// greedy and sampled — decode as each alone.
TEST(ModelsTest, BatchedSpeakerCallsDecodeAsEachAlone) {
  torch::manual_seed(4);
  Speaker model(F().Sizes());
  model->eval();
  const int64_t D = F().Sizes().feature;
  struct Call {
    std::vector<std::vector<float>> img, can;
    std::vector<int64_t> prefix;
    int n;
    double temperature;
    std::vector<Decoded> alone, batched;
  };
  std::vector<Call> calls;
  for (int k = 0; k < 9; ++k) {
    Call c;
    RandomViews(2 + k % 4, D, &c.img, &c.can);
    for (int w = 0; w < 3 + k; ++w) c.prefix.push_back(3 + (k * 7 + w * 5) % 20);
    c.n = k == 8 ? 9 : k % 2 == 0 ? 3 : 1;  // the last more rows than the small batcher's below
    c.temperature = k % 2 == 0 ? 0.6 : 0.0;
    calls.push_back(std::move(c));
  }
  auto run = [&](Call& c, SpeakerBatcher* batcher) {
    torch::Generator rng = at::detail::createCPUGenerator(21);
    return SpeakerGenerate(model, c.img, c.can, c.prefix, c.n, c.temperature, 15, &rng, c.n > 1, false, batcher);
  };
  for (Call& c : calls) c.alone = run(c, nullptr);
  // The worker waits for every active caller's step (up to 50 ms), so the calls' steps run together.
  SpeakerBatcher batcher(model, 256, std::chrono::milliseconds(50));
  // Batches of at most 4 rows: the 9-row call runs alone, the others split.
  SpeakerBatcher small(model, 4, std::chrono::milliseconds(50));
  for (SpeakerBatcher* b : {&batcher, &small}) {
    std::vector<std::thread> threads;
    for (Call& c : calls) threads.emplace_back([&] { c.batched = run(c, b); });
    for (std::thread& t : threads) t.join();
    for (size_t k = 0; k < calls.size(); ++k) {
      ASSERT_EQ(calls[k].batched.size(), calls[k].alone.size());
      for (size_t r = 0; r < calls[k].alone.size(); ++r) {
        EXPECT_EQ(calls[k].batched[r].words, calls[k].alone[r].words) << "call " << k << ", row " << r;
        EXPECT_NEAR(calls[k].batched[r].log_prob, calls[k].alone[r].log_prob, 1e-4) << "call " << k;
      }
    }
  }
  const SpeakerBatcher::Usage u = batcher.usage();
  EXPECT_GT(u.calls, 2 * u.batches) << "the calls' steps ran together";
  EXPECT_EQ(small.usage().rows, u.rows);
  EXPECT_GT(small.usage().batches, u.batches);
  // A malformed call fails alone, naming what is wrong; a batcher of another model is refused.
  const int64_t H = F().Sizes().hidden;
  std::tuple<torch::Tensor, torch::Tensor> hc{torch::zeros({1, 3, H}), torch::zeros({1, 3, H})};
  try {
    batcher.DecodeStep(torch::zeros({2}, torch::kInt64), hc, torch::zeros({2, 4, H}), torch::zeros({2, 4}, torch::kBool));
    ADD_FAILURE() << "no error";
  } catch (const std::invalid_argument& e) {
    EXPECT_THAT(e.what(), ::testing::HasSubstr("hc"));
  }
  Speaker other(F().Sizes());
  other->eval();
  SpeakerBatcher foreign(other);
  EXPECT_THROW(run(calls[0], &foreign), std::invalid_argument);
  EXPECT_EQ(u.rows, [&] {
    int64_t steps = 0;  // a call steps all its rows once after each word of its longest (the prefix gives the first)
    for (const Call& c : calls) {
      size_t longest = 0;
      for (const Decoded& d : c.alone) longest = std::max(longest, d.words.size());
      steps += static_cast<int64_t>(longest) * c.n;
    }
    return steps;
  }());
}

TEST(ModelsTest, TheSpeakerLearnsAnswersAndDecodesGreedilyAndBySampling) {
  auto examples = SpeakerExamples(F().episodes, *F().world, *F().features, F().vocab, AnswerViews::kNavigatorThenPath);
  ASSERT_TRUE(examples.ok()) << examples.status();
  std::vector<SpeakerExample> few(examples->begin(), examples->begin() + 16);
  torch::manual_seed(1);  // the initial weights (the default generator's seed is random in each process)
  Speaker model(F().Sizes());
  TrainOptions o;
  o.iterations = 240;  // 120 fitted the 16 questions to BLEU 0.13-0.76 from run to run (see below)
  o.batch = 16;
  o.learning_rate = 1e-3;
  o.log_every = 20;
  std::vector<double> losses;
  auto final_loss = TrainSpeaker(model, F().vocab, few, o, "semantic", [&](const TrainLog& l) { losses.push_back(l.loss); });
  ASSERT_TRUE(final_loss.ok()) << final_loss.status();
  EXPECT_LT(*final_loss, 0.5 * losses.front()) << ::testing::PrintToString(losses);
  model->eval();
  const SpeakerExample& e = few[1];  // an answer
  ASSERT_FALSE(e.question);
  const std::vector<int64_t> prefix(e.words.begin(), e.words.begin() + e.scored_from);
  auto greedy = SpeakerGenerate(model, e.img, e.can, prefix, 1, 0.0, 40);
  ASSERT_EQ(greedy.size(), 1u);
  EXPECT_FALSE(greedy[0].words.empty());
  EXPECT_LT(greedy[0].log_prob, 0.0);
  torch::Generator rng = at::detail::createCPUGenerator(5);
  auto sampled = SpeakerGenerate(model, e.img, e.can, prefix, 9, 0.6, 40, &rng);
  EXPECT_EQ(sampled.size(), 9u);
  // Greedy and samples in one batch: the first row is the greedy decode.
  auto mixed = SpeakerGenerate(model, e.img, e.can, prefix, 3, 0.6, 40, &rng, /*first_greedy=*/true);
  ASSERT_EQ(mixed.size(), 3u);
  EXPECT_EQ(mixed[0].words, greedy[0].words);
  EXPECT_NEAR(mixed[0].log_prob, greedy[0].log_prob, 1e-4);
  // BLEU of its greedy words against the examples' own: high on what it fitted, and each hypothesis is
  // the greedy decode of its context.
  const SpeakerBleuResult bleu = SpeakerBleu(model, F().vocab, few);
  EXPECT_EQ(bleu.question_count + bleu.answer_count, 16);
  EXPECT_EQ(bleu.hypotheses[1], F().vocab.DecodeWords(std::vector<int>(greedy[0].words.begin(), greedy[0].words.end())));
  EXPECT_GT(bleu.answers, 0.15) << "questions " << bleu.questions;
  EXPECT_GT(bleu.questions, 0.15) << "answers " << bleu.answers;
  // Against other references (the answers shifted by one) it is far lower.
  std::vector<SpeakerExample> shifted = few;
  for (size_t k = 0; k < shifted.size(); ++k) shifted[k].reference = few[(k + 2) % few.size()].reference;
  EXPECT_LT(SpeakerBleu(model, F().vocab, shifted).answers, bleu.answers);
}

}  // namespace
}  // namespace navchat::agents

namespace navchat::agents {
namespace {

TEST(ModelsTest, TheFusedInferenceEncoderEqualsTheTrainingLoop) {
  ModelSizes sizes;
  sizes.vocab = 60;
  sizes.feature = 8;
  torch::manual_seed(9);
  Navigator model(sizes);
  model->eval();
  const torch::Tensor history = torch::randint(1, sizes.vocab, {1, 37}, torch::kInt64);
  const NavigatorState loop = model->Encode(history);  // grad mode on: the step-by-step loop
  torch::NoGradGuard no_grad;
  const NavigatorState fused = model->Encode(history);
  EXPECT_TRUE(torch::allclose(loop.ctx, fused.ctx, 1e-5, 1e-6));
  EXPECT_TRUE(torch::allclose(loop.h, fused.h, 1e-5, 1e-6));
  EXPECT_TRUE(torch::allclose(loop.c, fused.c, 1e-5, 1e-6));
  EXPECT_TRUE(torch::equal(loop.mask, fused.mask));
}

// Several histories of different lengths at once (the step batcher's encodes): each row's states are
// those of the training loop, whose rows are independent, and of the row encoded on its own.
TEST(ModelsTest, ThePackedInferenceEncoderEqualsTheTrainingLoopRowByRow) {
  ModelSizes sizes;
  sizes.vocab = 60;
  sizes.feature = 8;
  torch::manual_seed(10);
  Navigator model(sizes);
  model->eval();
  const int64_t lengths[] = {12, 30, 1, 21};  // unsorted, one full row
  const torch::Tensor history = PaddedHistories(lengths, 30, sizes.vocab);
  const NavigatorState loop = model->Encode(history);
  torch::NoGradGuard no_grad;
  const NavigatorState packed = model->Encode(history);
  EXPECT_TRUE(torch::allclose(loop.ctx, packed.ctx, 1e-5, 1e-6));
  EXPECT_TRUE(torch::allclose(loop.h, packed.h, 1e-5, 1e-6));
  EXPECT_TRUE(torch::allclose(loop.c, packed.c, 1e-5, 1e-6));
  EXPECT_TRUE(torch::equal(loop.mask, packed.mask));
  EXPECT_EQ(packed.ctx.slice(1, 12, 30)[0].abs().sum().item<float>(), 0.0f);  // zero past a row's end
  const NavigatorState alone = model->Encode(history.slice(0, 3, 4));
  EXPECT_TRUE(torch::allclose(alone.h, packed.h.slice(0, 3, 4), 1e-5, 1e-6));
}

// The step batcher's step over shared contexts: rows of three histories (one of them a single id), in
// mixed order, get the logits and states Step gives each on its own copy of its history's context.
TEST(ModelsTest, TheSharedContextStepEqualsTheStepOnEachRowsOwnContext) {
  ModelSizes sizes;
  sizes.vocab = 60;
  sizes.feature = 8;
  torch::manual_seed(11);
  Navigator model(sizes);
  model->eval();
  torch::NoGradGuard no_grad;
  const int64_t lengths[] = {17, 30, 1};
  const torch::Tensor history = PaddedHistories(lengths, 30, sizes.vocab);
  const NavigatorState encoded = model->Encode(history);
  std::vector<NavigatorState> contexts;
  for (int64_t g = 0; g < 3; ++g) {
    contexts.push_back({{}, {}, encoded.ctx.slice(0, g, g + 1), encoded.mask.slice(0, g, g + 1)});
  }
  const std::vector<int64_t> context_of = {2, 0, 0, 1, 2, 1, 0};
  const torch::Tensor rows = torch::tensor(context_of, torch::kInt64);
  NavigatorState own{encoded.h.index_select(0, rows) + 0.1 * torch::randn({7, sizes.hidden}),
                     encoded.c.index_select(0, rows), encoded.ctx.index_select(0, rows), encoded.mask.index_select(0, rows)};
  torch::Tensor h = own.h.clone(), c = own.c.clone();
  const torch::Tensor prev = torch::randint(0, kStartAction + 1, {7}, torch::kInt64);
  const torch::Tensor feature = torch::rand({7, sizes.feature});
  const torch::Tensor want = model->Step(own, prev, feature);
  const torch::Tensor got = model->StepShared(h, c, prev, feature, contexts, context_of);
  EXPECT_TRUE(torch::allclose(got, want, 1e-5, 1e-6)) << (got - want).abs().max().item<float>();
  EXPECT_TRUE(torch::allclose(h, own.h, 1e-5, 1e-6));
  EXPECT_TRUE(torch::allclose(c, own.c, 1e-5, 1e-6));
}

// Learning encodes a game's histories as a trie (each dialogue the one before and an exchange more):
// every row's context and states are Encode's on it alone — prefixes shared within a group, rows of
// another group (another game) with the same ids kept apart, a row that is another's prefix.
TEST(ModelsTest, TheSharedPrefixEncoderEqualsEncodeOnEachRow) {
  ModelSizes sizes;
  sizes.vocab = 60;
  sizes.feature = 8;
  torch::manual_seed(12);
  Navigator model(sizes);
  model->eval();
  auto random = [&](int64_t n) {
    const torch::Tensor t = torch::randint(1, sizes.vocab, {n}, torch::kInt64);
    return std::vector<int64_t>(t.data_ptr<int64_t>(), t.data_ptr<int64_t>() + n);
  };
  const std::vector<int64_t> a = random(9), b = random(6), tail = random(3);
  auto join = [](std::vector<int64_t> x, const std::vector<int64_t>& y) {
    x.insert(x.end(), y.begin(), y.end());
    return x;
  };
  const std::vector<std::vector<int64_t>> ids = {join(a, tail), join(join(a, b), tail), a, join(a, tail), random(14)};
  const std::vector<int64_t> group = {0, 0, 0, 1, 1};
  const int64_t L = 20;
  const NavigatorState shared = model->EncodeShared(ids, group, L, {1, 2}, {1, 2, 3, 4, 5});
  torch::Tensor padded = torch::zeros({5, L}, torch::kInt64);
  for (int64_t r = 0; r < 5; ++r) {
    for (size_t k = 0; k < ids[r].size(); ++k) padded[r][static_cast<int64_t>(k)] = ids[r][k];
  }
  const NavigatorState alone = model->Encode(padded);  // grad mode: the training loop
  EXPECT_TRUE(torch::allclose(shared.ctx, alone.ctx, 1e-5, 1e-6)) << (shared.ctx - alone.ctx).abs().max().item<float>();
  EXPECT_TRUE(torch::allclose(shared.h, alone.h, 1e-5, 1e-6));
  EXPECT_TRUE(torch::allclose(shared.c, alone.c, 1e-5, 1e-6));
  EXPECT_TRUE(torch::equal(shared.mask, alone.mask));
  // Gradients reach the encoder's weights through the shared prefixes.
  shared.h.sum().backward();
  EXPECT_GT(model->encoder->named_parameters()["weight_hh_l0"].grad().norm().item<double>(), 0);
}

}  // namespace
}  // namespace navchat::agents
