// Loads Matterport connectivity graphs with all-pairs shortest paths and the navigable tables, and
// prints one JSON line: {"seconds": wall time, "peak_rss_mib": ..., "scans": ..., "pairs": ...}.
// bench/startup_vs_networkx.py runs it beside the networkx equivalent.
#include <sys/resource.h>

#include <chrono>
#include <cstdio>
#include <string>

#include "simulator/world.h"

int main(int argc, char** argv) {
  if (argc < 2) {
    std::fprintf(stderr, "usage: %s CONNECTIVITY_DIR\n", argv[0]);
    return 2;
  }
  const auto t0 = std::chrono::steady_clock::now();
  auto world = navchat::sim::LoadWorld({.connectivity_dir = argv[1]});
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  if (!world.ok()) {
    std::fprintf(stderr, "%s\n", std::string(world.status().message()).c_str());
    return 1;
  }
  long pairs = 0;
  for (const auto& s : (*world)->scenes()) pairs += static_cast<long>(s->num_viewpoints()) * s->num_viewpoints();
  rusage usage{};
  getrusage(RUSAGE_SELF, &usage);
  std::printf("{\"seconds\": %.6f, \"peak_rss_mib\": %.1f, \"scans\": %zu, \"pairs\": %ld}\n", seconds,
              usage.ru_maxrss / 1024.0, (*world)->scenes().size(), pairs);
  return 0;
}
