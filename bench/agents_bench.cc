// The learned agents' speed on this CPU (LibTorch 1.13): a navigator decoder step at batch 1 and 32,
// the speaker generating 20 tokens at batch 1 and 9, and pretraining examples per second, each beside
// a baseline from the same run (one Linear(512, 512) forward at the same batch).
#include "agents/blas.h"
#include "agents/models.h"
#include "agents/training.h"
#include "benchmark/benchmark.h"
#include "simulator/house_gen.h"

namespace navchat::agents {
namespace {

constexpr int64_t kFeature = 127;  // the semantic features' size

void BM_BaselineLinear512(benchmark::State& state) {
  torch::NoGradGuard no_grad;
  torch::nn::Linear linear(512, 512);
  const torch::Tensor x = torch::randn({state.range(0), 512});
  for (auto _ : state) benchmark::DoNotOptimize(linear(x));
}
BENCHMARK(BM_BaselineLinear512)->Arg(1)->Arg(32);

// What one core's multiply-adds reach here (LibTorch's GEMM, OpenBLAS): C[M, N] = A[M, K] B[K, N] at the
// shapes that matter, counted as 2MNK floating-point operations. Arg 0: square 1024 (the peak); arg 1:
// the navigator encoder's step at an RMM step's batch, [24, 512] x [512, 2048] (its recurrent product);
// arg 2: the same at one history, [1, 512] x [512, 2048]. The floor of an encoding is its tokens times
// the LSTM's 2 * 4H(E + H) operations a token (3.1 M at E 256, H 512) at the peak rate.
void BM_GemmGflops(benchmark::State& state) {
  torch::NoGradGuard no_grad;
  const int64_t shapes[3][3] = {{1024, 1024, 1024}, {24, 512, 2048}, {1, 512, 2048}};
  const auto [M, K, N] = shapes[state.range(0)];
  const torch::Tensor a = torch::randn({M, K}), b = torch::randn({K, N});
  for (auto _ : state) benchmark::DoNotOptimize(torch::mm(a, b));
  state.counters["GFLOP/s"] = benchmark::Counter(2e-9 * static_cast<double>(M * N * K), benchmark::Counter::kIsIterationInvariantRate);
}
BENCHMARK(BM_GemmGflops)->Arg(0)->Arg(1)->Arg(2);

void BM_NavigatorStep(benchmark::State& state) {
  torch::NoGradGuard no_grad;
  ModelSizes sizes;
  sizes.feature = kFeature;
  Navigator model(sizes);
  model->eval();
  const int64_t B = state.range(0);
  NavigatorState st = model->Encode(torch::randint(1, 1000, {B, kHistoryLength}, torch::kInt64));
  const torch::Tensor prev = torch::full({B}, kStartAction, torch::kInt64);
  const torch::Tensor feature = torch::rand({B, kFeature});
  for (auto _ : state) benchmark::DoNotOptimize(model->Step(st, prev, feature));
}
BENCHMARK(BM_NavigatorStep)->Arg(1)->Arg(32)->Unit(benchmark::kMicrosecond);

// Encoding one dialogue history of N tokens for inference (what every Rollout call of the agent server
// does first): the fused LSTM over the real tokens.
void BM_NavigatorEncodeHistory(benchmark::State& state) {
  torch::NoGradGuard no_grad;
  ModelSizes sizes;
  sizes.feature = kFeature;
  Navigator model(sizes);
  model->eval();
  const torch::Tensor history = torch::randint(1, 1000, {1, state.range(0)}, torch::kInt64);
  for (auto _ : state) benchmark::DoNotOptimize(model->Encode(history));
}
BENCHMARK(BM_NavigatorEncodeHistory)->Arg(20)->Arg(80)->Arg(160)->Unit(benchmark::kMillisecond);

// B histories of 80-160 tokens encoded as one packed batch (the step batcher's encodings: an RMM step's
// nine dialogues, or games at once); against B x BM_NavigatorEncodeHistory.
void BM_NavigatorEncodeHistoryBatch(benchmark::State& state) {
  torch::NoGradGuard no_grad;
  ModelSizes sizes;
  sizes.feature = kFeature;
  Navigator model(sizes);
  model->eval();
  const int64_t B = state.range(0);
  torch::Tensor history = torch::zeros({B, 160}, torch::kInt64);
  for (int64_t b = 0; b < B; ++b) {
    const int64_t real = 160 - (b * 80) / std::max<int64_t>(1, B);
    history[b].slice(0, 0, real).copy_(torch::randint(1, 1000, {real}, torch::kInt64));
  }
  for (auto _ : state) benchmark::DoNotOptimize(model->Encode(history));
  state.counters["histories_per_s"] = benchmark::Counter(static_cast<double>(B), benchmark::Counter::kIsIterationInvariantRate);
  // The LSTM's work, 2 * 4H(E + H) operations a real token, as a rate (compare BM_GemmGflops/0).
  const double tokens = history.ne(0).sum().item<double>();
  const double flops = tokens * 2.0 * 4 * sizes.hidden * (sizes.word_embedding + sizes.hidden);
  state.counters["tokens_per_s"] = benchmark::Counter(tokens, benchmark::Counter::kIsIterationInvariantRate);
  state.counters["GFLOP/s"] = benchmark::Counter(1e-9 * flops, benchmark::Counter::kIsIterationInvariantRate);
}
BENCHMARK(BM_NavigatorEncodeHistoryBatch)->Arg(1)->Arg(3)->Arg(9)->Arg(27)->Unit(benchmark::kMillisecond);

void BM_SpeakerTwentyTokens(benchmark::State& state) {
  torch::NoGradGuard no_grad;
  ModelSizes sizes;
  sizes.feature = kFeature;
  Speaker model(sizes);
  model->eval();
  const int64_t B = state.range(0);
  auto [ctx, mask] = model->Encode(torch::rand({B, 6, kFeature}), torch::rand({B, 6, kFeature}), torch::full({B}, 6, torch::kInt64));
  for (auto _ : state) {
    std::tuple<torch::Tensor, torch::Tensor> hc;
    torch::Tensor word = torch::full({B}, 3, torch::kInt64);
    for (int k = 0; k < 20; ++k) word = model->DecodeStep(word, hc, ctx, mask).argmax(1);
    benchmark::DoNotOptimize(word);
  }
}
BENCHMARK(BM_SpeakerTwentyTokens)->Arg(1)->Arg(9)->Unit(benchmark::kMillisecond);

// A learned guide's answer as RMM plays it: n = 3 decodes (the greedy one and two samples at 0.6) of 6
// views after a 16-word prefix (target and question), up to 20 words; arg 1: every row through the
// encoder and the prefix word by word (the baseline), arg 0: both shared (SpeakerGenerate's eval path).
void BM_SpeakerGenerateAnswer(benchmark::State& state) {
  ModelSizes sizes;
  sizes.feature = kFeature;
  torch::manual_seed(1);
  Speaker model(sizes);
  model->eval();
  std::vector<std::vector<float>> img(6, std::vector<float>(kFeature, 0.5f)), can = img;
  const std::vector<int64_t> prefix(16, 7);
  for (auto _ : state) {
    torch::Generator rng = at::detail::createCPUGenerator(1);
    benchmark::DoNotOptimize(SpeakerGenerate(model, img, can, prefix, 3, 0.6, 20, &rng, true, state.range(0) == 1));
  }
}
BENCHMARK(BM_SpeakerGenerateAnswer)->Arg(1)->Arg(0)->Unit(benchmark::kMillisecond);

struct Data {
  sim::GeneratedWorld gen = sim::GenerateWorld({.houses = 6, .seed = 11}).value();
  std::shared_ptr<const sim::World> world = sim::LoadWorldFromFiles(gen.files).value();
  std::unique_ptr<sim::FeatureStore> features = sim::FeatureStore::Semantic(world);
  std::vector<sim::Episode> episodes;
  Vocab vocab = Vocab::Build({}, {}, 1);
  Data() {
    episodes = sim::GeneratedEpisodes(gen, *world).value();
    vocab = BuildVocab(episodes, 1);
  }
};
Data& D() {
  static Data* d = new Data();
  return *d;
}

// A rollout of 10 episodes (student forcing), without and with the autograd graph.
void BM_NavigatorRollout(benchmark::State& state) {
  ModelSizes sizes;
  sizes.vocab = D().vocab.size();
  sizes.feature = D().features->dim();
  Navigator model(sizes);
  const std::vector<NavExample> examples = NavigatorExamples(D().episodes, *D().world, D().vocab, History::kAllQa);
  std::vector<const NavExample*> batch;
  for (int k = 0; k < 10; ++k) batch.push_back(&examples[k]);
  const bool grad = state.range(0) != 0;
  for (auto _ : state) {
    std::unique_ptr<torch::NoGradGuard> guard = grad ? nullptr : std::make_unique<torch::NoGradGuard>();
    RolloutResult r = Rollout(model, *D().features, batch, Feedback::kSample, 80, grad);
    state.counters["steps"] = r.steps;
  }
}
BENCHMARK(BM_NavigatorRollout)->Arg(0)->Arg(1)->Unit(benchmark::kMillisecond);

// One training iteration (batch 10, backward, Adam) at hidden size `hidden`; items = examples.
void PretrainingIterations(benchmark::State& state, int64_t hidden, Feedback feedback) {
  ModelSizes sizes;
  sizes.vocab = D().vocab.size();
  sizes.feature = D().features->dim();
  sizes.hidden = hidden;
  torch::manual_seed(1);
  Navigator model(sizes);
  torch::optim::Adam adam(model->parameters(), torch::optim::AdamOptions(1e-4));
  const std::vector<NavExample> examples = NavigatorExamples(D().episodes, *D().world, D().vocab, History::kAllQa);
  std::vector<const NavExample*> batch;
  for (int k = 0; k < 10; ++k) batch.push_back(&examples[k]);
  for (auto _ : state) {
    adam.zero_grad();
    RolloutResult r = Rollout(model, *D().features, batch, feedback, 80, true);
    r.loss.backward();
    adam.step();
    state.counters["steps"] = r.steps;
  }
  state.SetItemsProcessed(state.iterations() * 10);
}

// Student forcing at the reference's size, as `navchat train navigator` trains.
void BM_NavigatorPretrainingIteration(benchmark::State& state) { PretrainingIterations(state, 512, Feedback::kSample); }
BENCHMARK(BM_NavigatorPretrainingIteration)->Unit(benchmark::kMillisecond)->MinTime(3);

// At hidden size state.range(0) (`navchat train --hidden`), teacher forcing so that every size walks the
// same steps: the ratio of two sizes' times is what --hidden saves.
void BM_NavigatorPretrainingIterationHidden(benchmark::State& state) {
  PretrainingIterations(state, state.range(0), Feedback::kTeacher);
}
BENCHMARK(BM_NavigatorPretrainingIterationHidden)->Arg(512)->Arg(256)->Arg(128)->Unit(benchmark::kMillisecond)->MinTime(3);

void BM_SpeakerPretrainingIteration(benchmark::State& state) {
  ModelSizes sizes;
  sizes.vocab = D().vocab.size();
  sizes.feature = D().features->dim();
  Speaker model(sizes);
  torch::optim::RMSprop rms(model->parameters(), torch::optim::RMSpropOptions(1e-4));
  const std::vector<SpeakerExample> examples = SpeakerExamples(D().episodes, *D().world, *D().features, D().vocab, AnswerViews::kNavigatorThenPath).value();
  std::vector<const SpeakerExample*> batch;
  for (int k = 0; k < 10; ++k) batch.push_back(&examples[k]);
  for (auto _ : state) {
    rms.zero_grad();
    torch::Tensor loss = SpeakerLoss(model, batch);
    loss.backward();
    rms.step();
  }
  state.SetItemsProcessed(state.iterations() * 10);
}
BENCHMARK(BM_SpeakerPretrainingIteration)->Unit(benchmark::kMillisecond)->MinTime(3);

}  // namespace
}  // namespace navchat::agents

// BENCHMARK_MAIN, with the BLAS kernels in the context.
int main(int argc, char** argv) {
  benchmark::AddCustomContext("blas", navchat::agents::BlasDescription());
  benchmark::Initialize(&argc, argv);
  if (benchmark::ReportUnrecognizedArguments(argc, argv)) return 1;
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  return 0;
}
