#include "simulator/features.h"

#include <cmath>
#include <cstring>
#include <fstream>
#include <numbers>

#include "absl/strings/escaping.h"
#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_split.h"
#include "simulator/catalogue.h"
#include "simulator/metrics.h"

namespace navchat::sim {

const SemanticLayout& Semantic() {
  static const SemanticLayout layout = [] {
    SemanticLayout l{};
    int at = 0;
    l.objects = at, at += static_cast<int>(Objects().size());
    l.rooms = at, at += kNumRoomTypes;
    l.current_room = at, at += kNumRoomTypes;
    l.navigable = at, at += 2;
    l.door = at, at += 1;
    l.stairs = at, at += 2;
    l.angles = at, at += 4;
    l.size = at;
    return l;
  }();
  return layout;
}

std::vector<float> SemanticFeatures(const Scene& scene) {
  const SemanticLayout& L = Semantic();
  const int n = scene.num_viewpoints();
  std::vector<float> out(static_cast<size_t>(n) * kNumViews * L.size, 0.0f);
  // Per room: its type and object indices.
  std::vector<int> room_type(scene.rooms().size(), -1);
  std::vector<std::vector<int>> room_objects(scene.rooms().size());
  for (size_t r = 0; r < scene.rooms().size(); ++r) room_type[r] = RoomTypeIndex(scene.rooms()[r].category);
  for (const ObjectPlacement& o : scene.objects()) {
    const int k = ObjectIndex(o.category);
    if (k < 0) continue;
    for (int r : o.rooms) room_objects[r].push_back(k);
  }
  auto put_max = [](float& slot, float w) { slot = std::max(slot, w); };
  for (int v = 0; v < n; ++v) {
    const Viewpoint& here = scene.viewpoint(v);
    if (!here.included) continue;
    float* base = out.data() + static_cast<size_t>(v) * kNumViews * L.size;
    auto view = [&](int index) { return base + static_cast<size_t>(index) * L.size; };
    // What lies in each direction: viewpoints in the same room or visible from here.
    for (int u = 0; u < n; ++u) {
      const Viewpoint& there = scene.viewpoint(u);
      if (u == v || !there.included || there.room < 0) continue;
      if (there.room != here.room && !scene.Visible(v, u)) continue;
      const Eigen::Vector3d d = there.position - here.position;
      const double horizontal = std::hypot(d.x(), d.y());
      const double elevation = std::atan2(d.z(), horizontal);
      const int level = elevation < -std::numbers::pi / 12 ? 0 : elevation > std::numbers::pi / 12 ? 2 : 1;
      float* f = view(ViewIndex(HeadingStep(std::atan2(d.x(), d.y())), level));
      const float w = static_cast<float>(1.0 / (1.0 + d.norm()));
      if (room_type[there.room] >= 0) put_max(f[L.rooms + room_type[there.room]], w);
      for (int k : room_objects[there.room]) put_max(f[L.objects + k], w);
    }
    for (int index = 0; index < kNumViews; ++index) {
      float* f = view(index);
      const int heading_step = index % kHeadingSteps, level = index / kHeadingSteps;
      if (here.room >= 0) {
        if (level == 1) {
          for (int k : room_objects[here.room]) put_max(f[L.objects + k], 0.5f);
        }
        if (room_type[here.room] >= 0) f[L.current_room + room_type[here.room]] = 1.0f;
      }
      const std::span<const NavigableEntry> nav = scene.Navigable(v, index);
      f[L.navigable] = std::min(1.0f, static_cast<float>(nav.size()) / 4.0f);
      if (!nav.empty()) f[L.navigable + 1] = 1.0f / (1.0f + nav[0].distance);
      for (const NavigableEntry& e : nav) {
        const Viewpoint& to = scene.viewpoint(e.viewpoint);
        const float w = 1.0f / (1.0f + e.distance);
        if (to.room != here.room) put_max(f[L.door], w);
        const double dz = to.position.z() - here.position.z();
        if (dz > 1.0) put_max(f[L.stairs], w);
        if (dz < -1.0) put_max(f[L.stairs + 1], w);
      }
      const double heading = heading_step * kAngleStep, elev = (level - 1) * kAngleStep;
      f[L.angles] = static_cast<float>(std::sin(heading));
      f[L.angles + 1] = static_cast<float>(std::cos(heading));
      f[L.angles + 2] = static_cast<float>(std::sin(elev));
      f[L.angles + 3] = static_cast<float>(std::cos(elev));
    }
  }
  return out;
}

std::unique_ptr<FeatureStore> FeatureStore::Semantic(std::shared_ptr<const World> world) {
  auto store = std::unique_ptr<FeatureStore>(new FeatureStore());
  store->dim_ = sim::Semantic().size;
  store->kind_ = "semantic";
  store->world_ = std::move(world);
  return store;
}

absl::StatusOr<std::unique_ptr<FeatureStore>> FeatureStore::ReadTsv(const std::string& path) {
  std::ifstream in(path);
  if (!in) return absl::NotFoundError(absl::StrCat(path, ": cannot open"));
  auto store = std::unique_ptr<FeatureStore>(new FeatureStore());
  store->kind_ = absl::StrCat("tsv:", path);
  std::string line, bytes;
  int line_no = 0;
  while (std::getline(in, line)) {
    ++line_no;
    if (!line.empty() && line.back() == '\r') line.pop_back();
    if (line.empty()) continue;
    const std::string where = absl::StrCat(path, ":", line_no);
    std::vector<absl::string_view> f = absl::StrSplit(line, '\t');
    if (f.size() != 6) {
      return absl::InvalidArgumentError(absl::StrCat(where, ": ", f.size(),
                                                     " fields, expected 6 (scanId, viewpointId, image_w, image_h, vfov, features)"));
    }
    int number = 0;
    double vfov = 0;
    if (!absl::SimpleAtoi(f[2], &number) || !absl::SimpleAtoi(f[3], &number)) {
      return absl::InvalidArgumentError(absl::StrCat(where, ": image_w/image_h: not integers"));
    }
    if (!absl::SimpleAtod(f[4], &vfov)) return absl::InvalidArgumentError(absl::StrCat(where, ": vfov: not a number"));
    if (!absl::Base64Unescape(f[5], &bytes)) return absl::InvalidArgumentError(absl::StrCat(where, ": features: not base64"));
    if (bytes.empty() || bytes.size() % (4 * kNumViews) != 0) {
      return absl::InvalidArgumentError(absl::StrCat(where, ": features: ", bytes.size(),
                                                     " bytes, not 36 views of float32"));
    }
    const int dim = static_cast<int>(bytes.size() / (4 * kNumViews));
    if (store->dim_ == 0) store->dim_ = dim;
    if (dim != store->dim_) {
      return absl::InvalidArgumentError(absl::StrCat(where, ": features: ", dim, " per view, earlier rows have ", store->dim_));
    }
    std::vector<float> values(bytes.size() / 4);
    std::memcpy(values.data(), bytes.data(), bytes.size());  // little-endian float32, as the files are
    const std::string key = absl::StrCat(f[0], "_", f[1]);
    if (!store->by_viewpoint_.emplace(key, std::move(values)).second) {
      return absl::InvalidArgumentError(absl::StrCat(where, ": ", f[0], "/", f[1], " given twice"));
    }
  }
  if (store->by_viewpoint_.empty()) return absl::InvalidArgumentError(absl::StrCat(path, ": no rows"));
  return store;
}

absl::StatusOr<std::span<const float>> FeatureStore::Get(absl::string_view scan, absl::string_view viewpoint) const {
  const size_t per = static_cast<size_t>(kNumViews) * dim_;
  if (world_ == nullptr) {
    auto it = by_viewpoint_.find(absl::StrCat(scan, "_", viewpoint));
    if (it == by_viewpoint_.end()) {
      return absl::NotFoundError(absl::StrCat(kind_, ": no features for ", scan, "/", viewpoint));
    }
    return std::span<const float>(it->second);
  }
  const Scene* scene = world_->Find(scan);
  if (scene == nullptr) return absl::NotFoundError(absl::StrCat("features: scan ", scan, " is not loaded"));
  const std::optional<int> v = scene->Find(viewpoint);
  if (!v.has_value()) return absl::NotFoundError(absl::StrCat("features: no viewpoint ", viewpoint, " in ", scan));
  absl::MutexLock lock(&mu_);
  auto it = by_scan_.find(scan);
  if (it == by_scan_.end()) it = by_scan_.emplace(std::string(scan), SemanticFeatures(*scene)).first;
  return std::span<const float>(it->second.data() + per * *v, per);
}

absl::Status WriteFeatureTsv(const std::string& path,
                             const std::vector<std::tuple<std::string, std::string, std::vector<float>>>& rows) {
  std::string text;
  for (const auto& [scan, viewpoint, values] : rows) {
    const std::string bytes(reinterpret_cast<const char*>(values.data()), values.size() * sizeof(float));
    absl::StrAppend(&text, scan, "\t", viewpoint, "\t640\t480\t60\t", absl::Base64Escape(bytes), "\n");
  }
  return WriteFileAtomically(path, text);
}

}  // namespace navchat::sim
