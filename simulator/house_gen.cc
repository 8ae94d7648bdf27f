#include "simulator/house_gen.h"

#include <algorithm>
#include <cmath>
#include <filesystem>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "nlohmann/json.hpp"
#include "simulator/episode_gen.h"
#include "simulator/metrics.h"
#include "simulator/splitmix.h"
#include "simulator/status_macros.h"

namespace navchat::sim {
namespace {

// splitmix64 (simulator/splitmix.h), so worlds are the same on every platform.
class Rng {
 public:
  explicit Rng(uint64_t seed) : gen_(seed) {}
  uint64_t Next() { return gen_.Next(); }
  double Uniform(double lo, double hi) { return lo + (hi - lo) * static_cast<double>(Next() >> 11) * 0x1.0p-53; }
  bool Chance(double p) { return Uniform(0, 1) < p; }
  int Int(int n) { return static_cast<int>(Next() % static_cast<uint64_t>(n)); }

 private:
  SplitMix64 gen_;
};

uint64_t Mix(uint64_t a, uint64_t b) { return Rng(a * 0x100000001B3ull ^ (b + 0x632BE59BD9B4E019ull)).Next(); }

constexpr double kSpacing = 1.8;       // metres between viewpoints in a room
constexpr double kDoorWidth = 0.9;
constexpr double kSameRoomEdge = 2.75;  // longest edge between viewpoints of one room (some diagonals)
constexpr double kDoorEdge = 3.6;      // longest edge through a door (the closest pair is always joined)
// Real annotations name few of the CVDN target objects per room (0.86 on average): a room gets 0, 1
// 2 or 3 of them (15/45/30/10 %), the likeliest by affinity (times a random factor); scenery (chairs,
// windows, ...) by its affinity alone.

// Typical size rank, to give big slots big rooms.
int SizeRank(RoomType t) {
  switch (t) {
    case RoomType::kGarage: return 9;
    case RoomType::kLivingRoom: return 8;
    case RoomType::kBedroom: return 7;
    case RoomType::kKitchen: return 6;
    case RoomType::kDiningRoom: return 6;
    case RoomType::kOffice: return 5;
    case RoomType::kEntryway: return 4;
    case RoomType::kBathroom: return 3;
    case RoomType::kLaundry: return 3;
    case RoomType::kCloset: return 2;
    default: return 1;
  }
}

std::vector<RoomType> TypesForFloor(Rng& rng, int floor, int floors, int slots) {
  using T = RoomType;
  std::vector<T> wanted;
  if (floors == 1) {
    wanted = {T::kLivingRoom, T::kKitchen, T::kBedroom, T::kBathroom, T::kDiningRoom, T::kBedroom,
              T::kEntryway, T::kOffice, T::kLaundry, T::kCloset, T::kBathroom, T::kBedroom, T::kCloset};
    if (rng.Chance(0.35)) wanted.insert(wanted.begin() + 4, T::kGarage);
  } else if (floor == 0) {
    wanted = {T::kLivingRoom, T::kKitchen, T::kDiningRoom, T::kBathroom, T::kEntryway, T::kLaundry,
              T::kOffice, T::kCloset, T::kBedroom, T::kLivingRoom, T::kCloset};
    if (rng.Chance(0.4)) wanted.insert(wanted.begin() + 3, T::kGarage);
  } else {
    wanted = {T::kBedroom, T::kBathroom, T::kBedroom, T::kBedroom, T::kCloset, T::kOffice, T::kBathroom,
              T::kLaundry, T::kBedroom, T::kCloset, T::kOffice};
  }
  wanted.resize(std::min<size_t>(wanted.size(), slots));
  while (static_cast<int>(wanted.size()) < slots) wanted.push_back(rng.Chance(0.5) ? T::kBedroom : T::kCloset);
  std::stable_sort(wanted.begin(), wanted.end(), [](T a, T b) { return SizeRank(a) > SizeRank(b); });
  return wanted;
}

// Splits [x0, x1] into pieces 2.6..5.5 m wide.
std::vector<std::pair<double, double>> SplitStrip(Rng& rng, double x0, double x1) {
  std::vector<std::pair<double, double>> out;
  double at = x0;
  while (x1 - at > 5.5) {
    const double w = rng.Uniform(2.6, std::min(5.5, x1 - at - 2.6));
    out.emplace_back(at, at + w);
    at += w;
  }
  out.emplace_back(at, x1);
  return out;
}

// Does the segment p-q pass through the door's opening (crossing its wall)?
bool ThroughDoor(const GenViewpoint& p, const GenViewpoint& q, const GenDoor& d) {
  if (d.y0 == d.y1) {  // horizontal wall
    if ((p.y - d.y0) * (q.y - d.y0) >= 0) return false;
    const double t = (d.y0 - p.y) / (q.y - p.y);
    const double x = p.x + t * (q.x - p.x);
    return x >= d.x0 && x <= d.x1;
  }
  if ((p.x - d.x0) * (q.x - d.x0) >= 0) return false;
  const double t = (d.x0 - p.x) / (q.x - p.x);
  const double y = p.y + t * (q.y - p.y);
  return y >= d.y0 && y <= d.y1;
}

double Dist(const GenViewpoint& a, const GenViewpoint& b) { return std::hypot(a.x - b.x, a.y - b.y, a.z - b.z); }

void AddEdge(std::vector<std::vector<int>>& adj, int a, int b) {
  if (a == b || std::find(adj[a].begin(), adj[a].end(), b) != adj[a].end()) return;
  adj[a].push_back(b);
  adj[b].push_back(a);
}

}  // namespace

GenHouse GenerateHouse(uint64_t seed, int index) {
  Rng rng(Mix(seed, static_cast<uint64_t>(index)));
  GenHouse h;
  h.scan = absl::StrFormat("G%010x", Mix(seed ^ 0x5EEDull, static_cast<uint64_t>(index)) & 0xFFFFFFFFFFull);
  const double roll = rng.Uniform(0, 1);
  h.floors = roll < 0.45 ? 1 : roll < 0.9 ? 2 : 3;
  const double width = h.floors == 1 ? rng.Uniform(18.0, 32.0) : rng.Uniform(14.0, 24.0);
  const double bottom = rng.Uniform(3.4, 5.2), hall = rng.Uniform(1.5, 2.1), top = rng.Uniform(3.4, 5.2);
  const double hall_y0 = bottom, hall_y1 = bottom + hall;
  constexpr double kStairWidth = 2.6;

  for (int f = 0; f < h.floors; ++f) {
    const int hallway = static_cast<int>(h.rooms.size());
    h.rooms.push_back({RoomType::kHallway, f, {0, hall_y0, width, hall_y1}, {}, {}});
    int stairwell = -1;
    double top_x0 = 0;
    if (h.floors > 1) {
      stairwell = static_cast<int>(h.rooms.size());
      h.rooms.push_back({RoomType::kStairwell, f, {0, hall_y1, kStairWidth, hall_y1 + top}, {}, {}});
      top_x0 = kStairWidth;
    }
    // Slots on both sides of the hallway: (rect, side) with side 0 below, 1 above.
    std::vector<std::pair<Rect, int>> slots;
    for (auto [x0, x1] : SplitStrip(rng, 0, width)) slots.push_back({{x0, 0, x1, hall_y0}, 0});
    for (auto [x0, x1] : SplitStrip(rng, top_x0, width)) slots.push_back({{x0, hall_y1, x1, hall_y1 + top}, 1});
    std::vector<int> order(slots.size());
    for (size_t k = 0; k < order.size(); ++k) order[k] = static_cast<int>(k);
    std::stable_sort(order.begin(), order.end(), [&](int a, int b) {
      return slots[a].first.width() * slots[a].first.depth() > slots[b].first.width() * slots[b].first.depth();
    });
    const std::vector<RoomType> types = TypesForFloor(rng, f, h.floors, static_cast<int>(slots.size()));
    std::vector<int> room_of_slot(slots.size());
    for (size_t k = 0; k < order.size(); ++k) {
      room_of_slot[order[k]] = static_cast<int>(h.rooms.size());
      h.rooms.push_back({types[k], f, slots[order[k]].first, {}, {}});
    }
    // Doors: every room opens onto the hallway, except a closet beside a bedroom, which opens into it;
    // some neighbours share a door too.
    auto hall_door = [&](int room, int side) {
      const Rect& r = h.rooms[room].rect;
      const double c = rng.Uniform(r.x0 + 0.6, r.x1 - 0.6);
      const double y = side == 0 ? hall_y0 : hall_y1;
      h.doors.push_back({room, hallway, c - kDoorWidth / 2, y, c + kDoorWidth / 2, y});
    };
    auto side_door = [&](int a, int b) {
      const Rect& r = h.rooms[a].rect;
      const double x = std::abs(r.x1 - h.rooms[b].rect.x0) < 1e-9 ? r.x1 : r.x0;
      const double c = rng.Uniform(r.y0 + 0.6, r.y1 - 0.6);
      h.doors.push_back({a, b, x, c - kDoorWidth / 2, x, c + kDoorWidth / 2});
    };
    if (stairwell >= 0) hall_door(stairwell, 1);
    for (size_t s = 0; s < slots.size(); ++s) {
      const int room = room_of_slot[s];
      const RoomType type = h.rooms[room].type;
      // The neighbour along the strip (the next slot on the same side), if any.
      const int next = s + 1 < slots.size() && slots[s + 1].second == slots[s].second ? room_of_slot[s + 1] : -1;
      const int prev = s > 0 && slots[s - 1].second == slots[s].second ? room_of_slot[s - 1] : -1;
      bool joined = false;
      for (int other : {prev, next}) {
        if (other < 0 || joined) continue;
        const RoomType o = h.rooms[other].type;
        if (type == RoomType::kCloset && o == RoomType::kBedroom && rng.Chance(0.6)) {
          side_door(room, other);
          joined = true;
        }
      }
      if (!joined) hall_door(room, slots[s].second);
      if (next >= 0) {
        const RoomType o = h.rooms[next].type;
        auto pair = [&](RoomType a, RoomType b) { return (type == a && o == b) || (type == b && o == a); };
        if ((pair(RoomType::kKitchen, RoomType::kDiningRoom) || pair(RoomType::kLivingRoom, RoomType::kDiningRoom) ||
             pair(RoomType::kLivingRoom, RoomType::kKitchen) || pair(RoomType::kBedroom, RoomType::kBathroom) ||
             pair(RoomType::kLivingRoom, RoomType::kEntryway)) &&
            rng.Chance(0.6)) {
          side_door(room, next);
        }
      }
    }
  }

  // Viewpoints, about kSpacing apart, jittered, inside each room.
  for (size_t r = 0; r < h.rooms.size(); ++r) {
    GenRoom& room = h.rooms[r];
    const Rect& q = room.rect;
    const int nx = std::max(1, static_cast<int>(std::lround(q.width() / kSpacing)));
    const int ny = std::max(1, static_cast<int>(std::lround(q.depth() / kSpacing)));
    for (int i = 0; i < nx; ++i) {
      for (int j = 0; j < ny; ++j) {
        double x = q.x0 + (i + 0.5) * q.width() / nx + rng.Uniform(-0.25, 0.25);
        double y = q.y0 + (j + 0.5) * q.depth() / ny + rng.Uniform(-0.25, 0.25);
        x = std::clamp(x, q.x0 + 0.4, q.x1 - 0.4);
        y = std::clamp(y, q.y0 + 0.4, q.y1 - 0.4);
        const int v = static_cast<int>(h.viewpoints.size());
        const uint64_t a = Mix(Mix(seed, index), 2 * v), b = Mix(Mix(seed, index), 2 * v + 1);
        h.viewpoints.push_back({absl::StrFormat("%016x%016x", a, b), x, y,
                                room.floor * kGenFloorHeight + kGenCameraHeight, static_cast<int>(r)});
        room.viewpoints.push_back(v);
      }
    }
  }
  const int n = static_cast<int>(h.viewpoints.size());
  h.unobstructed.assign(n, {});
  h.visible.assign(n, {});
  for (const GenRoom& room : h.rooms) {
    for (int a : room.viewpoints) {
      for (int b : room.viewpoints) {
        if (a < b) {
          AddEdge(h.visible, a, b);
          if (Dist(h.viewpoints[a], h.viewpoints[b]) < kSameRoomEdge) AddEdge(h.unobstructed, a, b);
        }
      }
    }
  }
  for (const GenDoor& d : h.doors) {
    const double cx = (d.x0 + d.x1) / 2, cy = (d.y0 + d.y1) / 2;
    int best_a = -1, best_b = -1;
    double best = 1e300;
    for (int a : h.rooms[d.room_a].viewpoints) {
      for (int b : h.rooms[d.room_b].viewpoints) {
        const GenViewpoint &p = h.viewpoints[a], &q = h.viewpoints[b];
        if (ThroughDoor(p, q, d)) {
          AddEdge(h.visible, a, b);
          if (Dist(p, q) < kDoorEdge) AddEdge(h.unobstructed, a, b);
        }
        const double via = std::hypot(p.x - cx, p.y - cy) + std::hypot(q.x - cx, q.y - cy);
        if (via < best) best = via, best_a = a, best_b = b;
      }
    }
    AddEdge(h.unobstructed, best_a, best_b);  // a doorway is always passable
    AddEdge(h.visible, best_a, best_b);
  }
  // Stairs: the stairwell's viewpoint nearest the hallway on floor f to the farthest one on f + 1.
  for (int f = 0; f + 1 < h.floors; ++f) {
    int foot = -1, top = -1;
    for (const GenRoom& room : h.rooms) {
      if (room.type != RoomType::kStairwell) continue;
      for (int v : room.viewpoints) {
        if (room.floor == f && (foot < 0 || h.viewpoints[v].y < h.viewpoints[foot].y)) foot = v;
        if (room.floor == f + 1 && (top < 0 || h.viewpoints[v].y > h.viewpoints[top].y)) top = v;
      }
    }
    h.stairs.emplace_back(foot, top);
    AddEdge(h.unobstructed, foot, top);
    AddEdge(h.visible, foot, top);
  }
  for (auto& list : h.unobstructed) std::sort(list.begin(), list.end());
  for (auto& list : h.visible) std::sort(list.begin(), list.end());

  // Objects by affinity; every room holds at least one.
  const auto objects = Objects();
  for (GenRoom& room : h.rooms) {
    const int type = static_cast<int>(room.type);
    const double roll_k = rng.Uniform(0, 1);
    const int targets = roll_k < 0.15 ? 0 : roll_k < 0.6 ? 1 : roll_k < 0.9 ? 2 : 3;
    std::vector<std::pair<double, int>> keyed;
    for (int o = 0; o < kNumCvdnTargets; ++o) {
      const double key = objects[o].affinity[type] * rng.Uniform(0.6, 1.0);
      if (key > 0) keyed.emplace_back(-key, o);
    }
    std::sort(keyed.begin(), keyed.end());
    for (int k = 0; k < targets && k < static_cast<int>(keyed.size()); ++k) room.objects.push_back(keyed[k].second);
    for (size_t o = kNumCvdnTargets; o < objects.size(); ++o) {
      if (rng.Chance(objects[o].affinity[type])) room.objects.push_back(static_cast<int>(o));
    }
    std::sort(room.objects.begin(), room.objects.end());
    if (room.objects.empty()) room.objects.push_back(ObjectIndex(room.type == RoomType::kStairwell ? "railing" : "door"));
  }
  return h;
}

std::string ConnectivityJson(const GenHouse& h) {
  nlohmann::json items = nlohmann::json::array();
  const size_t n = h.viewpoints.size();
  for (size_t a = 0; a < n; ++a) {
    const GenViewpoint& v = h.viewpoints[a];
    std::vector<double> pose = {1, 0, 0, v.x, 0, 1, 0, v.y, 0, 0, 1, v.z, 0, 0, 0, 1};
    std::vector<bool> visible(n, false), unobstructed(n, false);
    for (int b : h.visible[a]) visible[b] = true;
    for (int b : h.unobstructed[a]) unobstructed[b] = true;
    items.push_back({{"image_id", v.id},
                     {"pose", pose},
                     {"included", true},
                     {"visible", visible},
                     {"unobstructed", unobstructed},
                     {"height", kGenCameraHeight}});
  }
  return items.dump();
}

absl::StatusOr<GeneratedWorld> GenerateWorld(const GenerateOptions& options) {
  if (options.houses < 1) return absl::InvalidArgumentError(absl::StrCat("houses: ", options.houses, ", expected >= 1"));
  GeneratedWorld world;
  nlohmann::json regions = nlohmann::json::object(), objects = nlohmann::json::object(),
                 categories = nlohmann::json::object();
  for (int i = 0; i < options.houses; ++i) {
    GenHouse house = GenerateHouse(options.seed, i);
    world.files.connectivity.emplace_back(house.scan, ConnectivityJson(house));
    nlohmann::json& reg = regions[house.scan] = nlohmann::json::object();
    nlohmann::json& obj = objects[house.scan] = nlohmann::json::object();
    nlohmann::json& cat = categories[house.scan] = nlohmann::json::object();
    for (size_t r = 0; r < house.rooms.size(); ++r) {
      const std::string region = std::to_string(r);
      nlohmann::json vps = nlohmann::json::array();
      for (int v : house.rooms[r].viewpoints) vps.push_back(house.viewpoints[v].id);
      reg[region] = vps;
      cat[region] = std::string(RoomTypeName(house.rooms[r].type));
      for (int o : house.rooms[r].objects) {
        const char* name = Objects()[o].name;
        if (!obj.contains(name)) obj[name] = nlohmann::json::array();
        obj[name].push_back(region);
      }
    }
    world.houses.push_back(std::move(house));
  }
  world.files.region_to_panorama = regions.dump();
  world.files.obj_regions = objects.dump();
  world.files.region_categories = categories.dump();
  // Splits by house: the last houses are test, those before them val_unseen.
  const int n = options.houses;
  const int test = n >= 3 ? std::max(1, static_cast<int>(std::lround(n * options.test_fraction))) : 0;
  const int unseen = n >= 3 ? std::max(1, static_cast<int>(std::lround(n * options.val_unseen_fraction))) : 0;
  nlohmann::json splits = {{"train", nlohmann::json::array()}, {"val_unseen", nlohmann::json::array()},
                           {"test", nlohmann::json::array()}};
  std::vector<std::string> split_of(n);
  for (int i = 0; i < n; ++i) {
    split_of[i] = i >= n - test ? "test" : i >= n - test - unseen ? "val_unseen" : "train";
    splits[split_of[i]].push_back(world.houses[i].scan);
  }
  world.splits = splits.dump(1);

  // Game set-ups and scripted games need the loaded scenes.
  ASSIGN_OR_RETURN(std::shared_ptr<const World> loaded,
                   LoadWorldFromFiles(world.files));
  std::vector<std::string> scans;
  for (const GenHouse& house : world.houses) scans.push_back(house.scan);
  ASSIGN_OR_RETURN(GeneratedGames games,
                   GenerateGames(*loaded, scans, split_of, options.seed, options.val_seen_fraction));
  world.files.target_tuples = games.target_tuples;
  world.episode_files = std::move(games.split_files);
  return world;
}

absl::StatusOr<std::vector<Episode>> GeneratedEpisodes(const GeneratedWorld& world, const World& loaded) {
  std::vector<Episode> out;
  for (const auto& [split, text] : world.episode_files) {
    ASSIGN_OR_RETURN(std::vector<Episode> eps, ParseEpisodes(text, absl::StrCat(split, ".json"), loaded));
    out.insert(out.end(), std::make_move_iterator(eps.begin()), std::make_move_iterator(eps.end()));
  }
  return out;
}

absl::Status WriteGeneratedWorld(const GeneratedWorld& world, const std::string& dir) {
  namespace fs = std::filesystem;
  std::error_code ec;
  fs::create_directories(fs::path(dir) / "matterport" / "connectivity", ec);
  if (!ec) fs::create_directories(fs::path(dir) / "cvdn", ec);
  if (ec) return absl::PermissionDeniedError(absl::StrCat(dir, ": cannot create folders: ", ec.message()));
  for (const auto& [scan, text] : world.files.connectivity) {
    RETURN_IF_ERROR(WriteFileAtomically(absl::StrCat(dir, "/matterport/connectivity/", scan, "_connectivity.json"), text));
  }
  RETURN_IF_ERROR(WriteFileAtomically(absl::StrCat(dir, "/matterport/splits.json"), world.splits));
  const std::pair<const char*, const std::string*> files[] = {
      {"house_region_to_panorama.json", &world.files.region_to_panorama},
      {"house_obj_regions.json", &world.files.obj_regions},
      {"house_target_tuple.json", &world.files.target_tuples},
      {"house_region_categories.json", &world.files.region_categories}};
  for (const auto& [name, text] : files) {
    RETURN_IF_ERROR(WriteFileAtomically(absl::StrCat(dir, "/cvdn/", name), *text));
  }
  for (const auto& [split, text] : world.episode_files) {
    RETURN_IF_ERROR(WriteFileAtomically(absl::StrCat(dir, "/cvdn/", split, ".json"), text));
  }
  return absl::OkStatus();
}

}  // namespace navchat::sim
