// A tiny built-in world, authored in code: two small houses (one floor; two floors joined by stairs)
// with rooms, objects, game set-ups and one CVDN-format game each. It is written as the same files
// the real data has, so the one loader serves both and navchat runs with no external data.
#ifndef NAVCHAT_SIMULATOR_SAMPLE_WORLD_H_
#define NAVCHAT_SIMULATOR_SAMPLE_WORLD_H_

#include <string>

#include "absl/status/status.h"
#include "simulator/world.h"

namespace navchat::sim {

// The sample as in-memory files; `episodes_json` is a CVDN-format dialogue file.
struct SampleFiles {
  WorldFiles world;
  std::string episodes_json;
};
const SampleFiles& SampleWorldFiles();

// Writes DIR/matterport/connectivity/<scan>_connectivity.json, DIR/cvdn/house_*.json and
// DIR/cvdn/sample_games.json (the layout of ../shared/data).
absl::Status WriteSampleWorld(const std::string& dir);

}  // namespace navchat::sim

#endif  // NAVCHAT_SIMULATOR_SAMPLE_WORLD_H_
