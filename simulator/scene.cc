#include "simulator/scene.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <queue>
#include <tuple>

#include "absl/status/status.h"
#include "absl/strings/str_cat.h"

namespace navchat::sim {
namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();
// Floors: a new level starts where the sorted floor heights (camera z - camera height) jump by more
// than this. Stairs viewpoints between levels bridge smaller gaps.
constexpr double kFloorGap = 1.5;

}  // namespace

int HeadingStep(double heading) {
  double h = std::fmod(heading, 2.0 * std::numbers::pi);
  if (h < 0) h += 2.0 * std::numbers::pi;
  long step = std::lround(h / kAngleStep);
  return static_cast<int>(step % kHeadingSteps);
}

int ElevationLevel(double elevation) {
  constexpr double kHalfStep = kAngleStep / 2.0;
  if (elevation < -kHalfStep) return 0;
  if (elevation > kHalfStep) return 2;
  return 1;
}

absl::StatusOr<std::shared_ptr<const Scene>> Scene::Build(SceneData data) {
  const int n = static_cast<int>(data.viewpoints.size());
  const std::string where = data.source.empty() ? data.scan : data.source;
  if (n == 0) return absl::InvalidArgumentError(absl::StrCat(where, ": scene has no viewpoints"));
  if (n > std::numeric_limits<int16_t>::max()) {
    return absl::InvalidArgumentError(absl::StrCat(where, ": ", n, " viewpoints; at most 32767 per scene"));
  }
  if (static_cast<int>(data.unobstructed.size()) != n) {
    return absl::InvalidArgumentError(absl::StrCat(where, ": unobstructed lists for ", data.unobstructed.size(),
                                                   " viewpoints, expected ", n));
  }
  if (!data.visible.empty() && static_cast<int>(data.visible.size()) != n) {
    return absl::InvalidArgumentError(
        absl::StrCat(where, ": visible lists for ", data.visible.size(), " viewpoints, expected ", n));
  }
  std::shared_ptr<Scene> scene(new Scene());
  scene->scan_ = std::move(data.scan);
  scene->source_ = data.source;
  scene->viewpoints_ = std::move(data.viewpoints);
  for (int i = 0; i < n; ++i) {
    auto [it, inserted] = scene->index_.emplace(scene->viewpoints_[i].id, i);
    if (!inserted) {
      return absl::InvalidArgumentError(absl::StrCat(where, ": [", i, "].image_id '", scene->viewpoints_[i].id,
                                                     "' repeats element [", it->second, "]"));
    }
    if (scene->viewpoints_[i].included) ++scene->num_included_;
  }

  // Adjacency: both ends included and unobstructed; the relation must be symmetric.
  std::vector<std::vector<char>> unob(n, std::vector<char>(n, 0));
  for (int i = 0; i < n; ++i) {
    for (int j : data.unobstructed[i]) {
      if (j < 0 || j >= n) {
        return absl::InvalidArgumentError(
            absl::StrCat(where, ": [", i, "].unobstructed names index ", j, " of ", n, " viewpoints"));
      }
      unob[i][j] = 1;
    }
  }
  scene->adj_offsets_.assign(n + 1, 0);
  for (int i = 0; i < n; ++i) {
    const Viewpoint& vi = scene->viewpoints_[i];
    if (vi.included) {
      for (int j = 0; j < n; ++j) {
        if (j == i || !unob[i][j] || !scene->viewpoints_[j].included) continue;
        if (!unob[j][i]) {
          return absl::InvalidArgumentError(absl::StrCat(
              where, ": asymmetric graph: [", i, "].unobstructed[", j, "] is true ('", vi.id, "' -> '",
              scene->viewpoints_[j].id, "') but [", j, "].unobstructed[", i, "] is false"));
        }
        scene->adj_.push_back(j);
        scene->adj_dist_.push_back((vi.position - scene->viewpoints_[j].position).norm());
        if (j > i) ++scene->num_edges_;
      }
    }
    scene->adj_offsets_[i + 1] = static_cast<int>(scene->adj_.size());
  }

  const size_t words_per_row = (n + 63) / 64;
  scene->visible_bits_.assign(words_per_row * n, 0);
  for (int i = 0; i < static_cast<int>(data.visible.size()); ++i) {
    for (int j : data.visible[i]) {
      if (j < 0 || j >= n) {
        return absl::InvalidArgumentError(
            absl::StrCat(where, ": [", i, "].visible names index ", j, " of ", n, " viewpoints"));
      }
      scene->visible_bits_[i * words_per_row + j / 64] |= uint64_t{1} << (j % 64);
    }
  }

  for (size_t r = 0; r < data.rooms.size(); ++r) {
    Room& room = data.rooms[r];
    for (int v : room.viewpoints) {
      if (v < 0 || v >= n) {
        return absl::InvalidArgumentError(
            absl::StrCat(where, ": room '", room.region, "' names viewpoint index ", v, " of ", n));
      }
      scene->viewpoints_[v].room = static_cast<int>(r);
    }
    if (!scene->room_index_.emplace(room.region, static_cast<int>(r)).second) {
      return absl::InvalidArgumentError(absl::StrCat(where, ": room '", room.region, "' given twice"));
    }
  }
  for (const ObjectPlacement& object : data.objects) {
    for (int r : object.rooms) {
      if (r < 0 || r >= static_cast<int>(data.rooms.size())) {
        return absl::InvalidArgumentError(
            absl::StrCat(where, ": object '", object.category, "' names room index ", r, " of ", data.rooms.size()));
      }
    }
  }
  scene->rooms_ = std::move(data.rooms);
  scene->objects_ = std::move(data.objects);

  scene->ComputeFloors();
  scene->ComputeShortestPaths();
  scene->ComputeNavigable();
  return std::shared_ptr<const Scene>(std::move(scene));
}

void Scene::ComputeFloors() {
  std::vector<std::pair<double, int>> heights;
  for (int i = 0; i < num_viewpoints(); ++i) {
    if (viewpoints_[i].included) {
      heights.emplace_back(viewpoints_[i].position.z() - viewpoints_[i].camera_height, i);
    }
  }
  std::sort(heights.begin(), heights.end());
  int floor = 0;
  for (size_t k = 0; k < heights.size(); ++k) {
    if (k > 0 && heights[k].first - heights[k - 1].first > kFloorGap) ++floor;
    viewpoints_[heights[k].second].floor = floor;
  }
  num_floors_ = heights.empty() ? 0 : floor + 1;
}

void Scene::ComputeShortestPaths() {
  const int n = num_viewpoints();
  const size_t nn = static_cast<size_t>(n) * n;
  dist_.assign(nn, kInf);
  next_.assign(nn, -1);
  pred_.assign(nn, -1);
  nodes_.assign(nn, 0);
  // networkx _dijkstra_multisource: heap of (distance, push counter, node); a node is final when
  // popped; a neighbour is relaxed only on a strictly shorter distance; neighbours in index order.
  using Item = std::tuple<double, int64_t, int>;
  std::priority_queue<Item, std::vector<Item>, std::greater<Item>> heap;
  std::vector<double> seen(n);
  std::vector<char> done(n);
  for (int s = 0; s < n; ++s) {
    if (!viewpoints_[s].included) continue;
    double* dist = &dist_[Index(s, 0)];
    int16_t* next = &next_[Index(s, 0)];
    int16_t* pred = &pred_[Index(s, 0)];
    uint16_t* nodes = &nodes_[Index(s, 0)];
    std::fill(seen.begin(), seen.end(), kInf);
    std::fill(done.begin(), done.end(), 0);
    int64_t counter = 0;
    seen[s] = 0.0;
    nodes[s] = 1;
    heap.emplace(0.0, counter++, s);
    while (!heap.empty()) {
      auto [d, unused, v] = heap.top();
      heap.pop();
      if (done[v]) continue;
      done[v] = 1;
      dist[v] = d;
      if (v != s) {
        const int p = pred[v];
        next[v] = static_cast<int16_t>(p == s ? v : next[p]);
        nodes[v] = static_cast<uint16_t>(nodes[p] + 1);
      }
      const int begin = adj_offsets_[v], end = adj_offsets_[v + 1];
      for (int k = begin; k < end; ++k) {
        const int u = adj_[k];
        const double vu = d + adj_dist_[k];
        if (done[u]) continue;
        if (vu < seen[u]) {
          seen[u] = vu;
          pred[u] = static_cast<int16_t>(v);
          heap.emplace(vu, counter++, u);
        }
      }
    }
  }
}

void Scene::ComputeNavigable() {
  const int n = num_viewpoints();
  nav_offsets_.assign(static_cast<size_t>(n) * kNumViews + 1, 0);
  const double cos_half_fov = std::cos(kHalfFovRadians);
  // MatterSim: heading 0 looks along +y, clockwise positive; camera direction (sin h, cos h).
  double cam_x[kHeadingSteps], cam_y[kHeadingSteps];
  for (int h = 0; h < kHeadingSteps; ++h) {
    cam_x[h] = std::sin(h * kAngleStep);
    cam_y[h] = std::cos(h * kAngleStep);
  }
  struct Neighbour {
    int viewpoint;
    double dx, dy, planar, pitch, distance;  // pitch = atan2(dz, |dxy|)
  };
  std::vector<Neighbour> neighbours;
  std::vector<std::pair<double, NavigableEntry>> candidates;
  for (int v = 0; v < n; ++v) {
    neighbours.clear();
    if (viewpoints_[v].included) {
      for (int k = adj_offsets_[v]; k < adj_offsets_[v + 1]; ++k) {
        const int u = adj_[k];
        const Eigen::Vector3d d = viewpoints_[u].position - viewpoints_[v].position;
        const double planar = std::hypot(d.x(), d.y());
        if (planar == 0.0) continue;  // normalize() of a zero vector is NaN in MatterSim: never visible
        neighbours.push_back({u, d.x(), d.y(), planar, std::atan2(d.z(), planar), d.norm()});
      }
    }
    for (int view = 0; view < kNumViews; ++view) {
      nav_offsets_[static_cast<size_t>(v) * kNumViews + view] = static_cast<int>(nav_.size());
      if (neighbours.empty()) continue;
      const int h = view % kHeadingSteps;
      const double cx = cam_x[h], cy = cam_y[h];
      const double elevation = (view / kHeadingSteps - 1) * kAngleStep;
      candidates.clear();
      for (const Neighbour& nb : neighbours) {
        if ((nb.dx * cx + nb.dy * cy) / nb.planar < cos_half_fov) continue;
        const double rel_heading = std::atan2(nb.dx * cy - nb.dy * cx, nb.dx * cx + nb.dy * cy);
        const double rel_elevation = nb.pitch - elevation;
        candidates.emplace_back(std::sqrt(rel_heading * rel_heading + rel_elevation * rel_elevation),
                                NavigableEntry{nb.viewpoint, static_cast<float>(rel_heading),
                                               static_cast<float>(rel_elevation), static_cast<float>(nb.distance)});
      }
      std::stable_sort(candidates.begin(), candidates.end(),
                       [](const auto& a, const auto& b) { return a.first < b.first; });
      for (const auto& [unused, entry] : candidates) nav_.push_back(entry);
    }
  }
  nav_offsets_.back() = static_cast<int>(nav_.size());
}

std::optional<int> Scene::Find(absl::string_view id) const {
  auto it = index_.find(id);
  if (it == index_.end()) return std::nullopt;
  return it->second;
}

std::span<const int> Scene::Neighbors(int i) const {
  return {adj_.data() + adj_offsets_[i], static_cast<size_t>(adj_offsets_[i + 1] - adj_offsets_[i])};
}

std::span<const double> Scene::NeighborDistances(int i) const {
  return {adj_dist_.data() + adj_offsets_[i], static_cast<size_t>(adj_offsets_[i + 1] - adj_offsets_[i])};
}

bool Scene::Adjacent(int i, int j) const {
  auto nb = Neighbors(i);
  return std::binary_search(nb.begin(), nb.end(), j);
}

bool Scene::Visible(int i, int j) const {
  const size_t words_per_row = (viewpoints_.size() + 63) / 64;
  return (visible_bits_[i * words_per_row + j / 64] >> (j % 64)) & 1;
}

std::vector<int> Scene::Path(int from, int to) const {
  if (nodes_[Index(from, to)] == 0) return {};
  std::vector<int> path(nodes_[Index(from, to)]);
  int v = to;
  for (size_t k = path.size(); k-- > 0;) {
    path[k] = v;
    v = pred_[Index(from, v)];
  }
  return path;
}

std::span<const NavigableEntry> Scene::Navigable(int viewpoint, int view) const {
  const size_t slot = static_cast<size_t>(viewpoint) * kNumViews + view;
  return {nav_.data() + nav_offsets_[slot], static_cast<size_t>(nav_offsets_[slot + 1] - nav_offsets_[slot])};
}

std::optional<int> Scene::FindRoom(absl::string_view region) const {
  auto it = room_index_.find(region);
  if (it == room_index_.end()) return std::nullopt;
  return it->second;
}

const ObjectPlacement* Scene::FindObject(absl::string_view category) const {
  for (const ObjectPlacement& o : objects_) {
    if (o.category == category) return &o;
  }
  return nullptr;
}

}  // namespace navchat::sim
