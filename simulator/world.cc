#include "simulator/world.h"

#include "simulator/catalogue.h"

#include <algorithm>
#include <atomic>
#include <filesystem>
#include <functional>
#include <thread>

#include "absl/status/status.h"
#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "simulator/json_util.h"
#include "simulator/status_macros.h"

namespace navchat::sim {

class WorldBuilder {
 public:
  static absl::StatusOr<std::shared_ptr<const World>> Build(std::vector<SceneData> scenes,
                                                            const WorldFiles& annotations,
                                                            const std::string& annotations_dir);
};

namespace {

constexpr absl::string_view kConnectivitySuffix = "_connectivity.json";
constexpr absl::string_view kRegionsFile = "house_region_to_panorama.json";
constexpr absl::string_view kObjectsFile = "house_obj_regions.json";
constexpr absl::string_view kCategoriesFile = "house_region_categories.json";
constexpr absl::string_view kTuplesFile = "house_target_tuple.json";

// Runs fn(0..n-1) on up to hardware_concurrency threads.
void ParallelFor(size_t n, const std::function<void(size_t)>& fn) {
  const size_t threads = std::min<size_t>(n, std::max(1u, std::thread::hardware_concurrency()));
  std::atomic<size_t> next{0};
  auto work = [&] {
    for (size_t i = next++; i < n; i = next++) fn(i);
  };
  std::vector<std::thread> pool;
  for (size_t t = 1; t < threads; ++t) pool.emplace_back(work);
  work();
  for (std::thread& t : pool) t.join();
}

std::string Elem(absl::string_view where, size_t i) { return absl::StrCat(where, "[", i, "]"); }
std::string Key(absl::string_view where, absl::string_view key) { return absl::StrCat(where, "[\"", key, "\"]"); }

absl::StatusOr<std::vector<int>> BoolMask(simdjson::dom::element e, absl::string_view where, size_t n) {
  ASSIGN_OR_RETURN(simdjson::dom::array a, json::Array(e, where));
  if (a.size() != n) {
    return absl::InvalidArgumentError(absl::StrCat(where, ": ", a.size(), " entries, expected one per viewpoint (", n, ")"));
  }
  std::vector<int> on;
  size_t j = 0;
  for (simdjson::dom::element b : a) {
    bool value;
    if (b.get_bool().get(value)) return json::Bool(b, Elem(where, j)).status();  // names the element
    if (value) on.push_back(static_cast<int>(j));
    ++j;
  }
  return on;
}

// Viewpoint id -> index in the scene data (linear maps are fine: built once per annotated scan).
absl::flat_hash_map<absl::string_view, int> IdIndex(const SceneData& data) {
  absl::flat_hash_map<absl::string_view, int> index;
  for (size_t i = 0; i < data.viewpoints.size(); ++i) index.emplace(data.viewpoints[i].id, static_cast<int>(i));
  return index;
}

absl::Status AttachRooms(simdjson::dom::object scans, absl::string_view source,
                         std::vector<SceneData>& scenes) {
  for (SceneData& data : scenes) {
    simdjson::dom::element regions_el;
    if (scans.at_key(data.scan).get(regions_el)) continue;  // scan without annotations
    const std::string where = absl::StrCat(source, ": ", Key("", data.scan));
    ASSIGN_OR_RETURN(simdjson::dom::object regions, json::Object(regions_el, where));
    auto index = IdIndex(data);
    for (auto [region_std, vps_el] : regions) {
      const absl::string_view region = json::Absl(region_std);
      const std::string rwhere = Key(where, region);
      ASSIGN_OR_RETURN(simdjson::dom::array vps, json::Array(vps_el, rwhere));
      Room room{std::string(region), "", {}};
      size_t k = 0;
      for (simdjson::dom::element vp_el : vps) {
        ASSIGN_OR_RETURN(absl::string_view vp, json::String(vp_el, Elem(rwhere, k)));
        auto it = index.find(vp);
        if (it == index.end()) {
          return absl::InvalidArgumentError(
              absl::StrCat(Elem(rwhere, k), ": unknown viewpoint '", vp, "' in scan ", data.scan));
        }
        room.viewpoints.push_back(it->second);
        ++k;
      }
      data.rooms.push_back(std::move(room));
    }
  }
  return absl::OkStatus();
}

absl::Status AttachObjects(simdjson::dom::object scans, absl::string_view source, std::vector<SceneData>& scenes) {
  for (SceneData& data : scenes) {
    simdjson::dom::element objects_el;
    if (scans.at_key(data.scan).get(objects_el)) continue;
    const std::string where = absl::StrCat(source, ": ", Key("", data.scan));
    ASSIGN_OR_RETURN(simdjson::dom::object objects, json::Object(objects_el, where));
    for (auto [category_std, regions_el] : objects) {
      const absl::string_view category = json::Absl(category_std);
      const std::string owhere = Key(where, category);
      ASSIGN_OR_RETURN(simdjson::dom::array regions, json::Array(regions_el, owhere));
      ObjectPlacement placement{std::string(category), {}};
      size_t k = 0;
      for (simdjson::dom::element r_el : regions) {
        ASSIGN_OR_RETURN(absl::string_view region, json::String(r_el, Elem(owhere, k)));
        auto it = std::find_if(data.rooms.begin(), data.rooms.end(), [&](const Room& r) { return r.region == region; });
        if (it == data.rooms.end()) {
          return absl::InvalidArgumentError(absl::StrCat(Elem(owhere, k), ": unknown region '", region,
                                                         "' (not in ", kRegionsFile, " for scan ", data.scan, ")"));
        }
        placement.rooms.push_back(static_cast<int>(it - data.rooms.begin()));
        ++k;
      }
      data.objects.push_back(std::move(placement));
    }
  }
  return absl::OkStatus();
}

absl::StatusOr<absl::flat_hash_map<std::string, std::vector<TargetTuple>>> ParseTuples(
    simdjson::dom::object scans, absl::string_view source, const World& world) {
  absl::flat_hash_map<std::string, std::vector<TargetTuple>> out;
  for (auto [scan_std, rows_el] : scans) {
    const absl::string_view scan = json::Absl(scan_std);
    const Scene* scene = world.Find(scan);
    if (scene == nullptr) continue;
    const std::string where = absl::StrCat(source, ": ", Key("", scan));
    ASSIGN_OR_RETURN(simdjson::dom::array rows, json::Array(rows_el, where));
    auto lookup = [&](simdjson::dom::element e, const std::string& w) -> absl::StatusOr<int> {
      ASSIGN_OR_RETURN(absl::string_view id, json::String(e, w));
      std::optional<int> i = scene->Find(id);
      if (!i) return absl::InvalidArgumentError(absl::StrCat(w, ": unknown viewpoint '", id, "' in scan ", scan));
      return *i;
    };
    std::vector<TargetTuple>& tuples = out[std::string(scan)];
    size_t r = 0;
    for (simdjson::dom::element row_el : rows) {
      const std::string rw = Elem(where, r++);
      ASSIGN_OR_RETURN(simdjson::dom::array row, json::Array(row_el, rw));
      if (row.size() != 5) {
        return absl::InvalidArgumentError(absl::StrCat(
            rw, ": expected [target, start_viewpoint, region, [end_viewpoints], [hops]], got ", row.size(), " entries"));
      }
      TargetTuple t;
      ASSIGN_OR_RETURN(absl::string_view target, json::String(row.at(0), Elem(rw, 0)));
      t.target = std::string(target);
      ASSIGN_OR_RETURN(t.start_viewpoint, lookup(row.at(1), Elem(rw, 1)));
      ASSIGN_OR_RETURN(absl::string_view region, json::String(row.at(2), Elem(rw, 2)));
      t.end_region = std::string(region);
      ASSIGN_OR_RETURN(simdjson::dom::array ends, json::Array(row.at(3), Elem(rw, 3)));
      size_t k = 0;
      for (simdjson::dom::element e : ends) {
        ASSIGN_OR_RETURN(int v, lookup(e, Elem(Elem(rw, 3), k++)));
        t.end_viewpoints.push_back(v);
      }
      ASSIGN_OR_RETURN(simdjson::dom::array hops, json::Array(row.at(4), Elem(rw, 4)));
      k = 0;
      for (simdjson::dom::element e : hops) {
        ASSIGN_OR_RETURN(int64_t h, json::Integer(e, Elem(Elem(rw, 4), k++)));
        t.end_hops.push_back(static_cast<int>(h));
      }
      tuples.push_back(std::move(t));
    }
  }
  return out;
}

}  // namespace

absl::StatusOr<SceneData> ParseConnectivity(std::string scan, absl::string_view json_text, std::string source) {
  simdjson::dom::parser parser;
  ASSIGN_OR_RETURN(simdjson::dom::element doc, json::Parse(parser, json_text, source));
  ASSIGN_OR_RETURN(simdjson::dom::array items, json::Array(doc, absl::StrCat(source, ": top level")));
  SceneData data;
  data.scan = std::move(scan);
  data.source = source;
  const size_t n = items.size();
  data.viewpoints.reserve(n);
  size_t i = 0;
  for (simdjson::dom::element item_el : items) {
    const std::string where = absl::StrCat(source, ": [", i, "]");
    ASSIGN_OR_RETURN(simdjson::dom::object item, json::Object(item_el, where));
    Viewpoint vp;
    ASSIGN_OR_RETURN(simdjson::dom::element id_el, json::Field(item, "image_id", where));
    ASSIGN_OR_RETURN(absl::string_view id, json::String(id_el, absl::StrCat(where, ".image_id")));
    if (id.empty()) return absl::InvalidArgumentError(absl::StrCat(where, ".image_id: empty"));
    vp.id = std::string(id);
    ASSIGN_OR_RETURN(simdjson::dom::element pose_el, json::Field(item, "pose", where));
    const std::string pwhere = absl::StrCat(where, ".pose");
    ASSIGN_OR_RETURN(simdjson::dom::array pose, json::Array(pose_el, pwhere));
    if (pose.size() != 16) {
      return absl::InvalidArgumentError(absl::StrCat(pwhere, ": ", pose.size(), " numbers, expected 16 (4x4 row-major)"));
    }
    for (int axis = 0; axis < 3; ++axis) {
      const size_t k = 3 + 4 * axis;
      ASSIGN_OR_RETURN(vp.position[axis], json::Number(pose.at(k), Elem(pwhere, k)));
    }
    ASSIGN_OR_RETURN(simdjson::dom::element inc_el, json::Field(item, "included", where));
    ASSIGN_OR_RETURN(vp.included, json::Bool(inc_el, absl::StrCat(where, ".included")));
    simdjson::dom::element h_el;
    if (!item.at_key("height").get(h_el)) {
      ASSIGN_OR_RETURN(vp.camera_height, json::Number(h_el, absl::StrCat(where, ".height")));
    }
    ASSIGN_OR_RETURN(simdjson::dom::element un_el, json::Field(item, "unobstructed", where));
    ASSIGN_OR_RETURN(std::vector<int> unobstructed, BoolMask(un_el, absl::StrCat(where, ".unobstructed"), n));
    data.unobstructed.push_back(std::move(unobstructed));
    simdjson::dom::element vis_el;
    if (!item.at_key("visible").get(vis_el)) {
      ASSIGN_OR_RETURN(std::vector<int> visible, BoolMask(vis_el, absl::StrCat(where, ".visible"), n));
      data.visible.push_back(std::move(visible));
    } else {
      data.visible.emplace_back();
    }
    data.viewpoints.push_back(std::move(vp));
    ++i;
  }
  return data;
}

namespace {

// {scan: {region: "bedroom"}}: every region must exist and every type be known.
absl::Status AttachCategories(simdjson::dom::object scans, const std::string& source, std::vector<SceneData>& scenes) {
  for (SceneData& data : scenes) {
    simdjson::dom::element regions;
    if (scans[json::Std(data.scan)].get(regions) != simdjson::SUCCESS) continue;
    const std::string where = absl::StrCat(source, ": ", data.scan);
    ASSIGN_OR_RETURN(simdjson::dom::object obj, json::Object(regions, where));
    for (auto [region_std, type_el] : obj) {
      const absl::string_view region = json::Absl(region_std);
      const std::string at = absl::StrCat(where, ".", region);
      ASSIGN_OR_RETURN(absl::string_view type, json::String(type_el, at));
      if (RoomTypeIndex(type) < 0) return absl::InvalidArgumentError(absl::StrCat(at, ": unknown room type '", type, "'"));
      auto room = std::find_if(data.rooms.begin(), data.rooms.end(), [&](const Room& r) { return r.region == region; });
      if (room == data.rooms.end()) return absl::InvalidArgumentError(absl::StrCat(at, ": unknown region"));
      room->category = std::string(type);
    }
  }
  return absl::OkStatus();
}

// Rooms with no stated type get the one their objects suggest.
void InferMissingCategories(std::vector<SceneData>& scenes) {
  for (SceneData& data : scenes) {
    std::vector<std::vector<int>> objects(data.rooms.size());
    for (const ObjectPlacement& o : data.objects) {
      const int k = ObjectIndex(o.category);
      if (k < 0) continue;
      for (int r : o.rooms) objects[r].push_back(k);
    }
    for (size_t r = 0; r < data.rooms.size(); ++r) {
      if (!data.rooms[r].category.empty()) continue;
      const int type = InferRoomType(objects[r]);
      if (type >= 0) {
        data.rooms[r].category = std::string(RoomTypeName(static_cast<RoomType>(type)));
        data.rooms[r].category_inferred = true;
      }
    }
  }
}

}  // namespace

absl::StatusOr<std::shared_ptr<const World>> WorldBuilder::Build(std::vector<SceneData> scenes,
                                                                 const WorldFiles& files,
                                                                 const std::string& dir) {
  auto name = [&](absl::string_view file) { return dir.empty() ? std::string(file) : absl::StrCat(dir, "/", file); };
  const bool annotated = !files.region_to_panorama.empty();
  if (annotated) {
    simdjson::dom::parser parser;
    const std::string source = name(kRegionsFile);
    ASSIGN_OR_RETURN(simdjson::dom::element doc, json::Parse(parser, files.region_to_panorama, source));
    ASSIGN_OR_RETURN(simdjson::dom::object scans, json::Object(doc, absl::StrCat(source, ": top level")));
    RETURN_IF_ERROR(AttachRooms(scans, source, scenes));
    if (!files.obj_regions.empty()) {
      simdjson::dom::parser oparser;
      const std::string osource = name(kObjectsFile);
      ASSIGN_OR_RETURN(simdjson::dom::element odoc, json::Parse(oparser, files.obj_regions, osource));
      ASSIGN_OR_RETURN(simdjson::dom::object oscans, json::Object(odoc, absl::StrCat(osource, ": top level")));
      RETURN_IF_ERROR(AttachObjects(oscans, osource, scenes));
    }
    if (!files.region_categories.empty()) {
      simdjson::dom::parser cparser;
      const std::string csource = name(kCategoriesFile);
      ASSIGN_OR_RETURN(simdjson::dom::element cdoc, json::Parse(cparser, files.region_categories, csource));
      ASSIGN_OR_RETURN(simdjson::dom::object cscans, json::Object(cdoc, absl::StrCat(csource, ": top level")));
      RETURN_IF_ERROR(AttachCategories(cscans, csource, scenes));
    }
    InferMissingCategories(scenes);
  }
  auto world = std::make_shared<World>();
  world->has_annotations_ = annotated;
  std::sort(scenes.begin(), scenes.end(), [](const SceneData& a, const SceneData& b) { return a.scan < b.scan; });
  for (size_t i = 1; i < scenes.size(); ++i) {
    if (scenes[i].scan == scenes[i - 1].scan) {
      return absl::InvalidArgumentError(absl::StrCat("scan ", scenes[i].scan, " given twice"));
    }
  }
  // Scenes are independent: build them (shortest paths, navigable tables) on all cores.
  std::vector<absl::StatusOr<std::shared_ptr<const Scene>>> built(scenes.size());
  ParallelFor(scenes.size(), [&](size_t i) { built[i] = Scene::Build(std::move(scenes[i])); });
  for (auto& scene : built) {
    if (!scene.ok()) return scene.status();
    world->index_.emplace((*scene)->scan(), static_cast<int>(world->scenes_.size()));
    world->scenes_.push_back(*std::move(scene));
  }
  if (!files.target_tuples.empty()) {
    simdjson::dom::parser parser;
    const std::string source = name(kTuplesFile);
    ASSIGN_OR_RETURN(simdjson::dom::element doc, json::Parse(parser, files.target_tuples, source));
    ASSIGN_OR_RETURN(simdjson::dom::object scans, json::Object(doc, absl::StrCat(source, ": top level")));
    ASSIGN_OR_RETURN(world->tuples_, ParseTuples(scans, source, *world));
  }
  return std::shared_ptr<const World>(std::move(world));
}

const Scene* World::Find(absl::string_view scan) const {
  auto it = index_.find(scan);
  return it == index_.end() ? nullptr : scenes_[it->second].get();
}

std::shared_ptr<const Scene> World::FindShared(absl::string_view scan) const {
  auto it = index_.find(scan);
  return it == index_.end() ? nullptr : scenes_[it->second];
}

const std::vector<TargetTuple>& World::TargetTuples(absl::string_view scan) const {
  static const std::vector<TargetTuple> kNone;
  auto it = tuples_.find(scan);
  return it == tuples_.end() ? kNone : it->second;
}

absl::StatusOr<std::shared_ptr<const World>> LoadWorld(const WorldOptions& options) {
  namespace fs = std::filesystem;
  std::error_code ec;
  if (!fs::is_directory(options.connectivity_dir, ec)) {
    return absl::NotFoundError(absl::StrCat(options.connectivity_dir, ": connectivity directory not found"));
  }
  std::vector<std::string> scans = options.scans;
  if (scans.empty()) {
    for (const auto& entry : fs::directory_iterator(options.connectivity_dir, ec)) {
      const std::string file = entry.path().filename().string();
      if (absl::EndsWith(file, kConnectivitySuffix)) scans.push_back(file.substr(0, file.size() - kConnectivitySuffix.size()));
    }
    if (ec) return absl::UnavailableError(absl::StrCat(options.connectivity_dir, ": ", ec.message()));
    if (scans.empty()) {
      return absl::NotFoundError(absl::StrCat(options.connectivity_dir, ": no *", kConnectivitySuffix, " files"));
    }
  }
  std::sort(scans.begin(), scans.end());
  std::vector<absl::StatusOr<SceneData>> parsed(scans.size());
  ParallelFor(scans.size(), [&](size_t i) {
    const std::string path = absl::StrCat(options.connectivity_dir, "/", scans[i], kConnectivitySuffix);
    absl::StatusOr<std::string> text = json::ReadFile(path);
    parsed[i] = text.ok() ? ParseConnectivity(scans[i], *text, path) : absl::StatusOr<SceneData>(text.status());
  });
  std::vector<SceneData> scenes;
  for (auto& data : parsed) {
    if (!data.ok()) return data.status();
    scenes.push_back(*std::move(data));
  }
  WorldFiles files;
  if (!options.annotations_dir.empty()) {
    const std::string& dir = options.annotations_dir;
    ASSIGN_OR_RETURN(files.region_to_panorama, json::ReadFile(absl::StrCat(dir, "/", kRegionsFile)));
    ASSIGN_OR_RETURN(files.obj_regions, json::ReadFile(absl::StrCat(dir, "/", kObjectsFile)));
    const std::string tuples_path = absl::StrCat(dir, "/", kTuplesFile);
    if (std::filesystem::exists(tuples_path, ec)) {
      ASSIGN_OR_RETURN(files.target_tuples, json::ReadFile(tuples_path));
    }
    const std::string categories_path = absl::StrCat(dir, "/", kCategoriesFile);
    if (std::filesystem::exists(categories_path, ec)) {
      ASSIGN_OR_RETURN(files.region_categories, json::ReadFile(categories_path));
    }
  }
  return WorldBuilder::Build(std::move(scenes), files, options.annotations_dir);
}

absl::StatusOr<std::shared_ptr<const World>> LoadWorldFromFiles(const WorldFiles& files) {
  std::vector<SceneData> scenes;
  for (const auto& [scan, text] : files.connectivity) {
    ASSIGN_OR_RETURN(SceneData data, ParseConnectivity(scan, text, absl::StrCat(scan, kConnectivitySuffix)));
    scenes.push_back(std::move(data));
  }
  return WorldBuilder::Build(std::move(scenes), files, "");
}

}  // namespace navchat::sim
