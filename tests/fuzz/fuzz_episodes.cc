// libFuzzer: a CVDN or NDH episodes file against the built-in sample world (simulator::ParseEpisodes).
#include <cstdint>
#include <memory>
#include <string>

#include "simulator/episode.h"
#include "simulator/sample_world.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  static const std::shared_ptr<const navchat::sim::World> world =
      navchat::sim::LoadWorldFromFiles(navchat::sim::SampleWorldFiles().world).value();
  (void)navchat::sim::ParseEpisodes(std::string(reinterpret_cast<const char*>(data), size), "fuzz.json", *world);
  return 0;
}
