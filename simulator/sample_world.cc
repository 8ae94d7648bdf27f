#include "simulator/sample_world.h"

#include <array>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "nlohmann/json.hpp"
#include "simulator/metrics.h"
#include "simulator/planner.h"
#include "simulator/status_macros.h"

namespace navchat::sim {
namespace {

struct RoomSpec {
  const char* category;
  double x0, y0, x1, y1;  // metres
  int floor;
  std::vector<const char*> objects;
};
struct HouseSpec {
  const char* scan;
  std::vector<RoomSpec> rooms;
  std::vector<std::pair<int, int>> doors;   // room pairs joined through their closest viewpoints
  std::vector<std::pair<int, int>> stairs;  // room pairs on different floors
};

constexpr double kFloorHeight = 3.0;
constexpr double kCameraHeight = 1.5;
constexpr double kSpacing = 2.0;

struct Built {
  std::string connectivity;
  nlohmann::json regions = nlohmann::json::object();
  nlohmann::json objects = nlohmann::json::object();
  std::vector<std::string> ids;
  std::vector<int> room_of;
  std::vector<std::vector<bool>> adj;
};

Built BuildHouse(const HouseSpec& house) {
  Built b;
  std::vector<std::array<double, 3>> pos;
  for (size_t r = 0; r < house.rooms.size(); ++r) {
    const RoomSpec& room = house.rooms[r];
    const int nx = std::max(1, static_cast<int>(std::round((room.x1 - room.x0) / kSpacing)));
    const int ny = std::max(1, static_cast<int>(std::round((room.y1 - room.y0) / kSpacing)));
    for (int i = 0; i < nx; ++i) {
      for (int j = 0; j < ny; ++j) {
        const double x = room.x0 + (i + 0.5) * (room.x1 - room.x0) / nx;
        const double y = room.y0 + (j + 0.5) * (room.y1 - room.y0) / ny;
        pos.push_back({x, y, room.floor * kFloorHeight + kCameraHeight});
        b.ids.push_back(absl::StrFormat("%s%03d%s", house.scan, static_cast<int>(b.ids.size()), std::string(20, '0')).substr(0, 32));
        b.room_of.push_back(static_cast<int>(r));
      }
    }
  }
  const size_t n = pos.size();
  auto dist = [&](size_t a, size_t c) {
    return std::hypot(pos[a][0] - pos[c][0], pos[a][1] - pos[c][1], pos[a][2] - pos[c][2]);
  };
  b.adj.assign(n, std::vector<bool>(n, false));
  for (size_t a = 0; a < n; ++a) {
    for (size_t c = a + 1; c < n; ++c) {
      if (b.room_of[a] == b.room_of[c] && dist(a, c) < 1.5 * kSpacing) b.adj[a][c] = b.adj[c][a] = true;
    }
  }
  auto join_closest = [&](int ra, int rb) {
    size_t best_a = 0, best_c = 0;
    double best = 1e9;
    for (size_t a = 0; a < n; ++a) {
      for (size_t c = 0; c < n; ++c) {
        if (b.room_of[a] == ra && b.room_of[c] == rb && dist(a, c) < best) best = dist(a, c), best_a = a, best_c = c;
      }
    }
    b.adj[best_a][best_c] = b.adj[best_c][best_a] = true;
  };
  for (auto [ra, rb] : house.doors) join_closest(ra, rb);
  for (auto [ra, rb] : house.stairs) join_closest(ra, rb);

  nlohmann::json items = nlohmann::json::array();
  for (size_t a = 0; a < n; ++a) {
    std::vector<double> pose = {1, 0, 0, pos[a][0], 0, 1, 0, pos[a][1], 0, 0, 1, pos[a][2], 0, 0, 0, 1};
    std::vector<bool> visible(n);
    for (size_t c = 0; c < n; ++c) visible[c] = c != a && (b.adj[a][c] || b.room_of[a] == b.room_of[c]);
    items.push_back({{"image_id", b.ids[a]},
                     {"pose", pose},
                     {"included", true},
                     {"visible", visible},
                     {"unobstructed", b.adj[a]},
                     {"height", kCameraHeight}});
  }
  b.connectivity = items.dump();
  for (size_t r = 0; r < house.rooms.size(); ++r) {
    nlohmann::json vps = nlohmann::json::array();
    for (size_t a = 0; a < n; ++a) {
      if (b.room_of[a] == static_cast<int>(r)) vps.push_back(b.ids[a]);
    }
    b.regions[std::to_string(r)] = vps;
    for (const char* object : house.rooms[r].objects) {
      if (!b.objects.contains(object)) b.objects[object] = nlohmann::json::array();
      b.objects[object].push_back(std::to_string(r));
    }
  }
  return b;
}

const std::vector<HouseSpec>& Houses() {
  static const auto* houses = new std::vector<HouseSpec>{
      {"sampleFlat01",
       {{"hallway", 0, 0, 8, 2, 0, {"picture"}},
        {"kitchen", 0, 2, 4, 6, 0, {"sink", "refrigerator"}},
        {"living room", 4, 2, 10, 8, 0, {"sofa", "plant", "tv"}},
        {"bedroom", 8, -4, 12, 0, 0, {"bed", "plant"}},
        {"bathroom", 4, -3, 8, 0, 0, {"toilet", "sink", "towel"}}},
       {{0, 1}, {0, 2}, {0, 4}, {2, 3}},
       {}},
      {"sampleDuplex2",
       {{"entryway", 0, 0, 4, 4, 0, {"plant"}},
        {"living room", 4, 0, 10, 6, 0, {"sofa", "tv"}},
        {"stairwell", 0, 4, 2, 6, 0, {}},
        {"hallway", 0, 4, 6, 6, 1, {"picture"}},
        {"bedroom", 0, 0, 4, 4, 1, {"bed", "plant"}},
        {"bathroom", 4, 0, 8, 4, 1, {"toilet", "towel"}}},
       {{0, 1}, {0, 2}, {3, 4}, {3, 5}},
       {{2, 3}}},
  };
  return *houses;
}

SampleFiles MakeSample() {
  SampleFiles files;
  nlohmann::json regions = nlohmann::json::object(), objects = nlohmann::json::object();
  std::vector<Built> built;
  for (const HouseSpec& house : Houses()) {
    built.push_back(BuildHouse(house));
    files.world.connectivity.emplace_back(house.scan, built.back().connectivity);
    regions[house.scan] = built.back().regions;
    objects[house.scan] = built.back().objects;
  }
  files.world.region_to_panorama = regions.dump();
  files.world.obj_regions = objects.dump();
  // Game set-ups and games need shortest paths: load the houses with the real loader first.
  absl::StatusOr<std::shared_ptr<const World>> world = LoadWorldFromFiles(files.world);
  if (!world.ok()) {
    // The sample is authored here; failing to load it is a programmer error.
    std::fprintf(stderr, "built-in sample world is invalid: %s\n", std::string(world.status().message()).c_str());
    std::abort();
  }
  nlohmann::json tuples = nlohmann::json::object(), games = nlohmann::json::array();
  int idx = 0;
  for (size_t h = 0; h < Houses().size(); ++h) {
    const HouseSpec& house = Houses()[h];
    const Scene& scene = *(*world)->Find(house.scan);
    const int start = 0;  // the first viewpoint of room 0
    nlohmann::json rows = nlohmann::json::array();
    std::vector<int> last_ends;
    for (size_t r = 1; r < house.rooms.size(); ++r) {
      bool has_plant = false;
      for (const char* o : house.rooms[r].objects) has_plant |= std::string(o) == "plant";
      if (!has_plant) continue;
      nlohmann::json ends = nlohmann::json::array(), hops = nlohmann::json::array();
      last_ends = scene.rooms()[r].viewpoints;
      for (int e : last_ends) {
        ends.push_back(scene.viewpoint(e).id);
        hops.push_back(scene.PathNodes(start, e));
      }
      rows.push_back({"plant", scene.viewpoint(start).id, std::to_string(r), ends, hops});
    }
    tuples[house.scan] = rows;
    auto ids = [&](const std::vector<int>& path) {
      nlohmann::json out = nlohmann::json::array();
      for (int v : path) out.push_back(scene.viewpoint(v).id);
      return out;
    };
    const std::vector<int> full = scene.Path(start, *PlannerEnd(scene, start, last_ends));
    games.push_back({{"idx", idx++},
                     {"scan", house.scan},
                     {"target", "plant"},
                     {"start_pano", {{"heading", 3.141592653589793}, {"elevation", 0.0}, {"pano", scene.viewpoint(start).id}}},
                     {"end_panos", ids(last_ends)},
                     {"nav_steps", ids(full)},
                     {"planner_nav_steps", ids(PlannerPath(scene, start, last_ends))},
                     {"dialog_history",
                      {{{"nav_idx", 0}, {"role", "navigator"}, {"message", "where is the plant?"}},
                       {{"nav_idx", 0}, {"role", "oracle"}, {"message", "go through the door ahead and keep going."}}}}});
  }
  files.world.target_tuples = tuples.dump();
  files.episodes_json = games.dump(1);
  return files;
}

}  // namespace

const SampleFiles& SampleWorldFiles() {
  static const SampleFiles* files = new SampleFiles(MakeSample());
  return *files;
}

absl::Status WriteSampleWorld(const std::string& dir) {
  namespace fs = std::filesystem;
  std::error_code ec;
  fs::create_directories(fs::path(dir) / "matterport" / "connectivity", ec);
  fs::create_directories(fs::path(dir) / "cvdn", ec);
  if (ec) return absl::PermissionDeniedError(absl::StrCat(dir, ": cannot create folders: ", ec.message()));
  const SampleFiles& files = SampleWorldFiles();
  for (const auto& [scan, text] : files.world.connectivity) {
    RETURN_IF_ERROR(WriteFileAtomically(absl::StrCat(dir, "/matterport/connectivity/", scan, "_connectivity.json"), text));
  }
  RETURN_IF_ERROR(WriteFileAtomically(absl::StrCat(dir, "/cvdn/house_region_to_panorama.json"), files.world.region_to_panorama));
  RETURN_IF_ERROR(WriteFileAtomically(absl::StrCat(dir, "/cvdn/house_obj_regions.json"), files.world.obj_regions));
  RETURN_IF_ERROR(WriteFileAtomically(absl::StrCat(dir, "/cvdn/house_target_tuple.json"), files.world.target_tuples));
  return WriteFileAtomically(absl::StrCat(dir, "/cvdn/sample_games.json"), files.episodes_json);
}

}  // namespace navchat::sim
