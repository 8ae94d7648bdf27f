#include "clients/map_render.h"

#include <algorithm>
#include <cmath>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "absl/strings/str_cat.h"
#include "simulator/catalogue.h"
#include "simulator/scripted.h"

namespace navchat::clients {
namespace {

// One pastel colour per room type (BGR); grey for unknown.
cv::Scalar RoomColour(const std::string& category) {
  static const cv::Scalar kColours[sim::kNumRoomTypes] = {
      {200, 180, 240}, {240, 220, 170}, {170, 220, 250}, {180, 240, 200}, {160, 200, 230}, {225, 225, 225},
      {230, 190, 200}, {240, 240, 180}, {200, 210, 190}, {190, 190, 210}, {210, 230, 240}, {180, 230, 230}};
  const int k = sim::RoomTypeIndex(category);
  return k < 0 ? cv::Scalar(215, 215, 215) : kColours[k];
}

}  // namespace

std::string RegionName(const sim::Scene& scene, int room) {
  if (room < 0 || room >= static_cast<int>(scene.rooms().size())) return "unnamed room";
  const sim::Room& r = scene.rooms()[room];
  if (!r.category.empty()) return r.category;
  std::vector<std::string> marks;
  for (int v : r.viewpoints) {
    for (int u : scene.Neighbors(v)) {
      if (std::abs(scene.viewpoint(u).position.z() - scene.viewpoint(v).position.z()) > 1.0 && marks.empty()) {
        marks.push_back("stairs");
      }
    }
  }
  for (const sim::ObjectPlacement& o : scene.objects()) {
    if (marks.size() >= 3) break;
    if (std::find(o.rooms.begin(), o.rooms.end(), room) == o.rooms.end()) continue;
    const std::string words = sim::ObjectWords(o.category);
    if (std::find(marks.begin(), marks.end(), words) == marks.end()) marks.push_back(words);
  }
  if (marks.size() > 2) marks.resize(2);
  if (marks.empty()) return "unnamed room";
  std::string out = absl::StrCat("room with the ", marks[0]);
  if (marks.size() > 1) absl::StrAppend(&out, " and the ", marks[1]);
  return out;
}

namespace {

absl::StatusOr<std::string> Png(const cv::Mat& img) {
  std::vector<uchar> png;
  if (!cv::imencode(".png", img, png)) return absl::InternalError("OpenCV could not encode the PNG");
  return std::string(png.begin(), png.end());
}

// RenderMapPng's image, before it is encoded.
absl::StatusOr<cv::Mat> RenderMap(const sim::Scene& scene, const MapOptions& o) {
  auto check = [&](int v, const char* what) -> absl::Status {
    if (v < 0 || v >= scene.num_viewpoints() || !scene.viewpoint(v).included) {
      return absl::InvalidArgumentError(absl::StrCat(what, ": viewpoint index ", v, " is not in scan ", scene.scan()));
    }
    return absl::OkStatus();
  };
  for (int v : o.trajectory) {
    if (absl::Status st = check(v, "trajectory"); !st.ok()) return st;
  }
  for (int v : o.planner_path) {
    if (absl::Status st = check(v, "planner path"); !st.ok()) return st;
  }
  if (o.start >= 0) {
    if (absl::Status st = check(o.start, "start"); !st.ok()) return st;
  }
  int floor = o.floor;
  if (floor < 0) floor = o.start >= 0 ? scene.viewpoint(o.start).floor : !o.trajectory.empty() ? scene.viewpoint(o.trajectory[0]).floor : 0;
  if (floor >= scene.num_floors()) {
    return absl::InvalidArgumentError(absl::StrCat("floor ", floor, ": scan ", scene.scan(), " has ", scene.num_floors()));
  }
  std::vector<bool> kept(scene.num_viewpoints(), o.only.empty());
  for (int v : o.only) {
    if (absl::Status st = check(v, "only"); !st.ok()) return st;
    kept[v] = true;
  }
  auto shown = [&](int v) { return kept[v] && scene.viewpoint(v).included && scene.viewpoint(v).floor == floor; };
  std::vector<int> on_floor;
  for (int v = 0; v < scene.num_viewpoints(); ++v) {
    if (shown(v)) on_floor.push_back(v);
  }
  if (on_floor.empty()) return absl::InvalidArgumentError(absl::StrCat("floor ", floor, " has no viewpoints"));
  double x0 = 1e300, y0 = 1e300, x1 = -1e300, y1 = -1e300;
  for (int v : on_floor) {
    const auto& p = scene.viewpoint(v).position;
    x0 = std::min(x0, p.x()), y0 = std::min(y0, p.y()), x1 = std::max(x1, p.x()), y1 = std::max(y1, p.y());
  }
  constexpr double kMargin = 2.0;
  const double scale = std::min(o.pixels_per_metre, 2000.0 / std::max(x1 - x0 + 2 * kMargin, y1 - y0 + 2 * kMargin));
  const int top = o.title ? 30 : 0;  // the title's band
  const int width = static_cast<int>((x1 - x0 + 2 * kMargin) * scale), height = static_cast<int>((y1 - y0 + 2 * kMargin) * scale) + top;
  cv::Mat img(height, width, CV_8UC3, cv::Scalar(255, 255, 255));
  auto px = [&](int v) {
    const auto& p = scene.viewpoint(v).position;
    return cv::Point(static_cast<int>((p.x() - x0 + kMargin) * scale), static_cast<int>((y1 - p.y() + kMargin) * scale) + top);
  };
  const int pad = static_cast<int>(0.7 * scale);
  auto hull_of = [&](const std::vector<int>& vps) {
    std::vector<cv::Point> pts, hull;
    for (int v : vps) {
      if (!shown(v)) continue;
      const cv::Point c = px(v);
      for (int k = 0; k < 8; ++k) {  // a padded octagon around each viewpoint
        pts.emplace_back(c.x + static_cast<int>(pad * std::cos(k * M_PI / 4)), c.y + static_cast<int>(pad * std::sin(k * M_PI / 4)));
      }
    }
    if (!pts.empty()) cv::convexHull(pts, hull);
    return hull;
  };
  // Rooms, then labels on top.
  for (const sim::Room& room : scene.rooms()) {
    const std::vector<cv::Point> hull = hull_of(room.viewpoints);
    if (hull.empty()) continue;
    cv::fillConvexPoly(img, hull, RoomColour(room.category), cv::LINE_AA);
    cv::polylines(img, hull, true, cv::Scalar(120, 120, 120), 1, cv::LINE_AA);
  }
  if (!o.goal_viewpoints.empty()) {
    const std::vector<cv::Point> hull = hull_of(o.goal_viewpoints);
    if (!hull.empty()) cv::polylines(img, hull, true, cv::Scalar(40, 40, 220), 4, cv::LINE_AA);
  }
  for (int v : on_floor) {
    for (int u : scene.Neighbors(v)) {
      if (u > v && shown(u)) cv::line(img, px(v), px(u), cv::Scalar(150, 150, 150), 1, cv::LINE_AA);
      if (scene.viewpoint(u).floor != floor && kept[u]) {  // stairs
        cv::drawMarker(img, px(v), cv::Scalar(0, 120, 200), cv::MARKER_TRIANGLE_UP, static_cast<int>(scale * 0.6), 2);
      }
    }
  }
  for (int v : on_floor) cv::circle(img, px(v), std::max(2, static_cast<int>(scale * 0.08)), cv::Scalar(90, 90, 90), cv::FILLED, cv::LINE_AA);
  auto path_line = [&](const std::vector<int>& path, cv::Scalar colour, int thickness) {
    for (size_t k = 1; k < path.size(); ++k) {
      if (scene.viewpoint(path[k - 1]).floor == floor && scene.viewpoint(path[k]).floor == floor) {
        cv::line(img, px(path[k - 1]), px(path[k]), colour, thickness, cv::LINE_AA);
      }
    }
  };
  // The planner path wide and under the trajectory: where they share edges both show.
  path_line(o.planner_path, cv::Scalar(0, 150, 255), 7);
  path_line(o.trajectory, cv::Scalar(200, 90, 20), 3);
  if (!o.trajectory.empty() && scene.viewpoint(o.trajectory.back()).floor == floor) {
    const cv::Point now = px(o.trajectory.back());
    cv::circle(img, now, static_cast<int>(scale * 0.2), cv::Scalar(200, 90, 20), cv::FILLED, cv::LINE_AA);
    if (!std::isnan(o.heading)) {  // where the navigator faces: image y grows downwards, world y upwards
      const double len = std::max(14.0, scale * 0.9);
      const cv::Point tip(now.x + static_cast<int>(len * std::sin(o.heading)), now.y - static_cast<int>(len * std::cos(o.heading)));
      cv::arrowedLine(img, now, tip, cv::Scalar(200, 90, 20), std::max(2, static_cast<int>(scale * 0.08)), cv::LINE_AA, 0, 0.4);
    }
  }
  if (o.start >= 0 && scene.viewpoint(o.start).floor == floor) {
    cv::circle(img, px(o.start), static_cast<int>(scale * 0.25), cv::Scalar(40, 170, 40), cv::FILLED, cv::LINE_AA);
  }
  for (const sim::Room& room : scene.rooms()) {
    std::vector<int> here;
    for (int v : room.viewpoints) {
      if (shown(v)) here.push_back(v);
    }
    if (here.empty()) continue;
    const std::string label = RegionName(scene, static_cast<int>(&room - scene.rooms().data()));
    cv::Point c(0, 0);
    for (int v : here) c += px(v);
    c = cv::Point(c.x / static_cast<int>(here.size()), c.y / static_cast<int>(here.size()));
    const double font = std::clamp(scale / 80.0, 0.35, 0.8);
    const cv::Size size = cv::getTextSize(label, cv::FONT_HERSHEY_SIMPLEX, font, 1, nullptr);
    cv::putText(img, label, cv::Point(c.x - size.width / 2, c.y - pad / 2), cv::FONT_HERSHEY_SIMPLEX, font,
                cv::Scalar(40, 40, 40), 1, cv::LINE_AA);
  }
  if (o.title) {
    cv::putText(img, absl::StrCat(scene.scan(), "  floor ", floor + 1, " of ", scene.num_floors()), cv::Point(8, 20),
                cv::FONT_HERSHEY_SIMPLEX, 0.55, cv::Scalar(0, 0, 0), 1, cv::LINE_AA);
  }
  return img;
}

}  // namespace

absl::StatusOr<std::string> RenderMapPng(const sim::Scene& scene, const MapOptions& options) {
  absl::StatusOr<cv::Mat> img = RenderMap(scene, options);
  if (!img.ok()) return img.status();
  return Png(*img);
}

std::vector<int> FloorsOf(const sim::Scene& scene, const MapOptions& o) {
  std::vector<int> floors;
  auto add = [&](int v) {
    if (v >= 0 && v < scene.num_viewpoints()) floors.push_back(scene.viewpoint(v).floor);
  };
  add(o.start);
  for (int v : o.trajectory) add(v);
  for (int v : o.goal_viewpoints) add(v);
  if (floors.empty()) floors.push_back(0);
  std::sort(floors.begin(), floors.end());
  floors.erase(std::unique(floors.begin(), floors.end()), floors.end());
  return floors;
}

absl::StatusOr<std::string> RenderFloorsPng(const sim::Scene& scene, const MapOptions& options) {
  std::vector<cv::Mat> images;
  int width = 0;
  // Top to bottom: the highest floor first, as floors stand.
  const std::vector<int> floors = FloorsOf(scene, options);
  for (auto it = floors.rbegin(); it != floors.rend(); ++it) {
    MapOptions one = options;
    one.floor = *it;
    absl::StatusOr<cv::Mat> img = RenderMap(scene, one);
    if (!img.ok()) return img.status();
    width = std::max(width, img->cols);
    images.push_back(*std::move(img));
  }
  for (cv::Mat& img : images) {  // the same width, white on the right
    if (img.cols < width) cv::copyMakeBorder(img, img, 0, 0, 0, width - img.cols, cv::BORDER_CONSTANT, cv::Scalar(255, 255, 255));
  }
  cv::Mat all;
  cv::vconcat(images, all);
  return Png(all);
}

}  // namespace navchat::clients
