// A seeded, deterministic generator of houses: floors with a hallway spine, typed rooms on both sides,
// doors, stairs, viewpoints about 2 m apart, line-of-sight `visible`/`unobstructed` from the room
// geometry (walls block, doors pass), and objects by room-type affinity. It writes the files a real
// house has, so the one loader serves both (docs/world.md).
#ifndef NAVCHAT_SIMULATOR_HOUSE_GEN_H_
#define NAVCHAT_SIMULATOR_HOUSE_GEN_H_

#include <cstdint>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "simulator/catalogue.h"
#include "simulator/episode.h"
#include "simulator/world.h"

namespace navchat::sim {

// Axis-aligned rectangle in metres on one floor.
struct Rect {
  double x0, y0, x1, y1;
  double width() const { return x1 - x0; }
  double depth() const { return y1 - y0; }
  bool Contains(double x, double y, double margin = 0) const {
    return x >= x0 - margin && x <= x1 + margin && y >= y0 - margin && y <= y1 + margin;
  }
};

struct GenRoom {
  RoomType type;
  int floor;
  Rect rect;
  std::vector<int> objects;     // indices into Objects()
  std::vector<int> viewpoints;  // indices into GenHouse::viewpoints
};

// An opening in the wall between two rooms of one floor: the segment (x0,y0)-(x1,y1) on the wall.
struct GenDoor {
  int room_a, room_b;
  double x0, y0, x1, y1;
};

struct GenViewpoint {
  std::string id;
  double x, y, z;  // camera position
  int room;
};

struct GenHouse {
  std::string scan;
  int floors = 1;
  std::vector<GenRoom> rooms;
  std::vector<GenDoor> doors;
  std::vector<GenViewpoint> viewpoints;
  std::vector<std::pair<int, int>> stairs;  // viewpoint pairs joined across floors
  std::vector<std::vector<int>> unobstructed;  // symmetric adjacency lists
  std::vector<std::vector<int>> visible;
};

inline constexpr double kGenFloorHeight = 3.0;
inline constexpr double kGenCameraHeight = 1.5;

// House `index` of the world seeded `seed`: the same pair gives the same house, byte for byte.
GenHouse GenerateHouse(uint64_t seed, int index);

// The house's three files: connectivity JSON, and its entries of the region and object files.
std::string ConnectivityJson(const GenHouse& house);

struct GeneratedWorld {
  std::vector<GenHouse> houses;
  WorldFiles files;  // connectivity, region/object/category annotations, target tuples
  std::string splits;               // {"train": [scan…], "val_unseen": […], "test": […]}
  std::vector<std::pair<std::string, std::string>> episode_files;  // split -> CVDN games JSON
};

struct GenerateOptions {
  int houses = 40;
  uint64_t seed = 1;
  double val_unseen_fraction = 0.15, test_fraction = 0.15;  // of houses
  double val_seen_fraction = 0.15;                           // of the train houses' episodes
};

// Houses, game set-ups by CVDN's recipe, and scripted dialogues for every game.
absl::StatusOr<GeneratedWorld> GenerateWorld(const GenerateOptions& options);

// Every split's games, parsed against `loaded` (the world's files, loaded), train first.
absl::StatusOr<std::vector<Episode>> GeneratedEpisodes(const GeneratedWorld& world, const World& loaded);

// Writes `world` as the real data lays it out: DIR/matterport/connectivity/<scan>_connectivity.json,
// DIR/matterport/splits.json, DIR/cvdn/house_{region_to_panorama,obj_regions,target_tuple,
// region_categories}.json and DIR/cvdn/<split>.json. Every file through a temporary and a rename.
absl::Status WriteGeneratedWorld(const GeneratedWorld& world, const std::string& dir);

}  // namespace navchat::sim

#endif  // NAVCHAT_SIMULATOR_HOUSE_GEN_H_
