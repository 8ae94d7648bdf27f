// libFuzzer: the CVDN annotation files (region_to_panorama, obj_regions, target_tuples, region categories)
// over the built-in sample's houses, loaded as a world (simulator::LoadWorldFromFiles). The input is the
// four texts, separated by NUL bytes.
#include <cstdint>
#include <string>
#include <vector>

#include "absl/strings/str_split.h"
#include "simulator/sample_world.h"
#include "simulator/world.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  static const navchat::sim::WorldFiles* sample = new navchat::sim::WorldFiles(navchat::sim::SampleWorldFiles().world);
  std::vector<std::string> parts = absl::StrSplit(std::string(reinterpret_cast<const char*>(data), size), '\0');
  parts.resize(4);
  navchat::sim::WorldFiles files;
  files.connectivity = sample->connectivity;
  files.region_to_panorama = parts[0];
  files.obj_regions = parts[1];
  files.target_tuples = parts[2];
  files.region_categories = parts[3];
  (void)navchat::sim::LoadWorldFromFiles(files);
  return 0;
}
