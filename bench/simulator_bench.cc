// In-process simulator speed: random-walk steps and fork (a NavState copy), each beside a baseline
// measured in the same run. Needs NAVCHAT_DATA_DIR (the real data folder) or runs on the built-in sample.
#include <cstdlib>
#include <random>

#include "benchmark/benchmark.h"
#include "simulator/nav_state.h"
#include "simulator/sample_world.h"
#include "simulator/world.h"

namespace navchat::sim {
namespace {

std::shared_ptr<const World> BenchWorld() {
  static std::shared_ptr<const World> world = [] {
    const char* data = std::getenv("NAVCHAT_DATA_DIR");
    absl::StatusOr<std::shared_ptr<const World>> w =
        data ? LoadWorld({.connectivity_dir = std::string(data) + "/matterport/connectivity"})
             : LoadWorldFromFiles(SampleWorldFiles().world);
    if (!w.ok()) {
      std::fprintf(stderr, "%s\n", std::string(w.status().message()).c_str());
      std::exit(1);
    }
    return *w;
  }();
  return world;
}

struct Walker {
  std::vector<NavState> starts;
  std::vector<Action> actions;
  Walker() {
    std::mt19937 rng(1);
    for (const auto& scene : BenchWorld()->scenes()) {
      for (int i = 0; i < scene->num_viewpoints(); ++i) {
        if (scene->viewpoint(i).included && !scene->Neighbors(i).empty()) {
          starts.push_back(*NavState::Start(scene.get(), i, 0.0));
        }
      }
    }
    // Forward half the time, so walks move; stop rarely (then a new start).
    for (int k = 0; k < (1 << 16); ++k) {
      const unsigned r = rng() % 100;
      actions.push_back(r < 50 ? Action::kForward : r < 99 ? static_cast<Action>(r % 4) : Action::kStop);
    }
  }
};

const Walker& TheWalker() {
  static const Walker* walker = new Walker();
  return *walker;
}

// A random walk: one Apply per iteration.
void BM_RandomWalkStep(benchmark::State& state) {
  const Walker& w = TheWalker();
  NavState s = w.starts[0];
  size_t k = 0, start = 0;
  for (auto _ : state) {
    absl::Status st = s.Apply(w.actions[k++ & 0xffff]);
    benchmark::DoNotOptimize(st);
    if (s.stopped()) s = w.starts[++start % w.starts.size()];
  }
  state.SetItemsProcessed(state.iterations());
}
BENCHMARK(BM_RandomWalkStep);

// Baseline: one random read of the same navigable tables (what a step fundamentally is).
void BM_BaselineTableRead(benchmark::State& state) {
  const Walker& w = TheWalker();
  size_t k = 0;
  int sum = 0;
  for (auto _ : state) {
    const NavState& s = w.starts[(k * 2654435761u) % w.starts.size()];
    auto nav = s.Navigable();
    sum += nav.empty() ? 0 : nav[0].viewpoint;
    ++k;
  }
  benchmark::DoNotOptimize(sum);
  state.SetItemsProcessed(state.iterations());
}
BENCHMARK(BM_BaselineTableRead);

// Fork: a session's navigation state is copied.
void BM_Fork(benchmark::State& state) {
  const Walker& w = TheWalker();
  size_t k = 0;
  for (auto _ : state) {
    NavState copy = w.starts[k++ % w.starts.size()];
    benchmark::DoNotOptimize(copy);
  }
}
BENCHMARK(BM_Fork);

// Baseline: copying one 32-character viewpoint id.
void BM_BaselineCopyViewpointId(benchmark::State& state) {
  const std::string& id = BenchWorld()->scenes()[0]->viewpoint(0).id;
  for (auto _ : state) {
    std::string copy = id;
    benchmark::DoNotOptimize(copy);
  }
}
BENCHMARK(BM_BaselineCopyViewpointId);

}  // namespace
}  // namespace navchat::sim

BENCHMARK_MAIN();
