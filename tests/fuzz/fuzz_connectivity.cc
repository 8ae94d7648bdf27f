// libFuzzer: one Matterport connectivity file (simulator::ParseConnectivity).
#include <cstdint>
#include <string>

#include "simulator/world.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  (void)navchat::sim::ParseConnectivity("fuzzscan", std::string(reinterpret_cast<const char*>(data), size), "fuzz.json");
  return 0;
}
