#include "simulator/episode.h"

#include <numbers>

#include "absl/status/status.h"
#include "absl/strings/str_cat.h"
#include "simulator/json_util.h"
#include "simulator/status_macros.h"

namespace navchat::sim {
namespace {

// Field readers bound to one element of the file, so every error names file, element and field.
class Reader {
 public:
  Reader(simdjson::dom::object obj, std::string where, const Scene* scene)
      : obj_(obj), where_(std::move(where)), scene_(scene) {}

  const std::string& where() const { return where_; }
  bool Has(absl::string_view key) const {
    simdjson::dom::element e;
    return !obj_.at_key(json::Std(key)).get(e) && !e.is_null();
  }
  std::string At(absl::string_view key) const { return absl::StrCat(where_, ".", key); }

  absl::StatusOr<std::string> Str(absl::string_view key) const {
    ASSIGN_OR_RETURN(simdjson::dom::element e, json::Field(obj_, key, where_));
    ASSIGN_OR_RETURN(absl::string_view s, json::String(e, At(key)));
    return std::string(s);
  }
  // An id that files write as a number or a string.
  absl::StatusOr<std::string> Id(absl::string_view key) const {
    ASSIGN_OR_RETURN(simdjson::dom::element e, json::Field(obj_, key, where_));
    int64_t i;
    if (!e.get_int64().get(i)) return absl::StrCat(i);
    ASSIGN_OR_RETURN(absl::string_view s, json::String(e, At(key)));
    return std::string(s);
  }
  absl::StatusOr<double> Num(absl::string_view key) const {
    ASSIGN_OR_RETURN(simdjson::dom::element e, json::Field(obj_, key, where_));
    return json::Number(e, At(key));
  }
  absl::StatusOr<std::optional<double>> OptNum(absl::string_view key) const {
    if (!Has(key)) return std::optional<double>();
    ASSIGN_OR_RETURN(double d, Num(key));
    return std::optional<double>(d);
  }
  absl::StatusOr<int> Viewpoint(simdjson::dom::element e, const std::string& where) const {
    ASSIGN_OR_RETURN(absl::string_view id, json::String(e, where));
    std::optional<int> v = scene_->Find(id);
    if (!v) return absl::InvalidArgumentError(absl::StrCat(where, ": unknown viewpoint '", id, "' in scan ", scene_->scan()));
    if (!scene_->viewpoint(*v).included) {
      return absl::InvalidArgumentError(
          absl::StrCat(where, ": viewpoint '", id, "' of scan ", scene_->scan(), " is not included in the graph"));
    }
    return *v;
  }
  absl::StatusOr<std::vector<int>> Path(absl::string_view key, bool required) const {
    if (!Has(key)) {
      if (required) return absl::InvalidArgumentError(absl::StrCat(At(key), ": missing"));
      return std::vector<int>();
    }
    ASSIGN_OR_RETURN(simdjson::dom::element e, json::Field(obj_, key, where_));
    ASSIGN_OR_RETURN(simdjson::dom::array a, json::Array(e, At(key)));
    std::vector<int> out;
    size_t k = 0;
    for (simdjson::dom::element v : a) {
      ASSIGN_OR_RETURN(int vp, Viewpoint(v, absl::StrCat(At(key), "[", k++, "]")));
      out.push_back(vp);
    }
    return out;
  }
  absl::StatusOr<std::vector<DialogTurn>> Dialog(absl::string_view key) const {
    std::vector<DialogTurn> out;
    if (!Has(key)) return out;
    ASSIGN_OR_RETURN(simdjson::dom::element e, json::Field(obj_, key, where_));
    ASSIGN_OR_RETURN(simdjson::dom::array a, json::Array(e, At(key)));
    size_t k = 0;
    for (simdjson::dom::element t : a) {
      const std::string tw = absl::StrCat(At(key), "[", k++, "]");
      ASSIGN_OR_RETURN(simdjson::dom::object turn_obj, json::Object(t, tw));
      Reader turn(turn_obj, tw, scene_);
      DialogTurn d;
      ASSIGN_OR_RETURN(std::string role, turn.Str("role"));
      if (role == "navigator") {
        d.speaker = Speaker::kNavigator;
      } else if (role == "oracle" || role == "guide") {
        d.speaker = Speaker::kGuide;
      } else {
        return absl::InvalidArgumentError(
            absl::StrCat(turn.At("role"), ": '", role, "', expected 'navigator' or 'oracle'"));
      }
      ASSIGN_OR_RETURN(d.message, turn.Str("message"));
      if (turn.Has("nav_idx")) {
        ASSIGN_OR_RETURN(simdjson::dom::element ni, json::Field(turn_obj, "nav_idx", tw));
        ASSIGN_OR_RETURN(int64_t nav_idx, json::Integer(ni, turn.At("nav_idx")));
        d.nav_idx = static_cast<int>(nav_idx);
      }
      out.push_back(std::move(d));
    }
    return out;
  }
  absl::StatusOr<simdjson::dom::element> Get(absl::string_view key) const { return json::Field(obj_, key, where_); }

 private:
  simdjson::dom::object obj_;
  std::string where_;
  const Scene* scene_;
};

absl::StatusOr<const Scene*> SceneOf(simdjson::dom::object obj, const std::string& where, const World& world) {
  ASSIGN_OR_RETURN(simdjson::dom::element e, json::Field(obj, "scan", where));
  ASSIGN_OR_RETURN(absl::string_view scan, json::String(e, absl::StrCat(where, ".scan")));
  const Scene* scene = world.Find(scan);
  if (scene == nullptr) {
    return absl::NotFoundError(absl::StrCat(where, ".scan: scan '", scan, "' is not loaded"));
  }
  return scene;
}

absl::StatusOr<Episode> ParseNdh(const Reader& r, const Scene& scene) {
  Episode ep;
  ep.view.kind = EpisodeKind::kNdh;
  ep.view.scan = scene.scan();
  ASSIGN_OR_RETURN(ep.view.id, r.Id("inst_idx"));
  ASSIGN_OR_RETURN(ep.view.target, r.Str("target"));
  if (r.Has("game_idx")) {
    ASSIGN_OR_RETURN(double g, r.Num("game_idx"));
    ep.view.game_idx = static_cast<int>(g);
  }
  ASSIGN_OR_RETURN(simdjson::dom::element sp_el, r.Get("start_pano"));
  ASSIGN_OR_RETURN(simdjson::dom::object sp_obj, json::Object(sp_el, r.At("start_pano")));
  Reader sp(sp_obj, r.At("start_pano"), &scene);
  ASSIGN_OR_RETURN(simdjson::dom::element pano, sp.Get("pano"));
  ASSIGN_OR_RETURN(ep.view.start_viewpoint, sp.Viewpoint(pano, sp.At("pano")));
  ASSIGN_OR_RETURN(ep.view.start_heading, sp.Num("heading"));
  ASSIGN_OR_RETURN(ep.view.history, r.Dialog("dialog_history"));
  ASSIGN_OR_RETURN(ep.view.nav_history, r.Path("nav_history", false));
  ASSIGN_OR_RETURN(ep.goal.end_viewpoints, r.Path("end_panos", true));
  ASSIGN_OR_RETURN(ep.goal.planner_path, r.Path("planner_path", false));
  ASSIGN_OR_RETURN(ep.goal.player_path, r.Path("player_path", false));
  ASSIGN_OR_RETURN(ep.goal.r2r_success, r.OptNum("R2R_success"));
  ASSIGN_OR_RETURN(ep.goal.r2r_oracle_success, r.OptNum("R2R_oracle_success"));
  ASSIGN_OR_RETURN(ep.goal.r2r_spl, r.OptNum("R2R_spl"));
  ASSIGN_OR_RETURN(ep.goal.r2r_oracle_spl, r.OptNum("R2R_oracle_spl"));
  return ep;
}

absl::StatusOr<Episode> ParseCvdn(const Reader& r, const Scene& scene) {
  Episode ep;
  ep.view.kind = EpisodeKind::kCvdnGame;
  ep.view.scan = scene.scan();
  ASSIGN_OR_RETURN(ep.view.id, r.Id("idx"));
  ASSIGN_OR_RETURN(ep.view.target, r.Str("target"));
  ASSIGN_OR_RETURN(ep.goal.player_path, r.Path("nav_steps", true));
  if (ep.goal.player_path.empty()) return absl::InvalidArgumentError(absl::StrCat(r.At("nav_steps"), ": empty"));
  ASSIGN_OR_RETURN(ep.goal.planner_path, r.Path("planner_nav_steps", false));
  ASSIGN_OR_RETURN(ep.goal.end_viewpoints, r.Path("end_panos", true));
  ASSIGN_OR_RETURN(ep.goal.reference_dialog, r.Dialog("dialog_history"));
  ep.view.start_viewpoint = ep.goal.player_path.front();
  // The game's start heading: start_pano.heading when given; else the camera when the first question
  // was asked (what the released code uses); else pi, the web client's initial camera.
  ep.view.start_heading = std::numbers::pi;
  bool have_heading = false;
  if (r.Has("start_pano")) {
    ASSIGN_OR_RETURN(simdjson::dom::element sp_el, r.Get("start_pano"));
    simdjson::dom::object sp_obj;
    if (!sp_el.get_object().get(sp_obj)) {
      Reader sp(sp_obj, r.At("start_pano"), &scene);
      if (sp.Has("pano")) {
        ASSIGN_OR_RETURN(simdjson::dom::element pano, sp.Get("pano"));
        ASSIGN_OR_RETURN(int start, sp.Viewpoint(pano, sp.At("pano")));
        if (start != ep.view.start_viewpoint) {
          return absl::InvalidArgumentError(absl::StrCat(sp.At("pano"), ": '", scene.viewpoint(start).id,
                                                         "' differs from nav_steps[0]"));
        }
      }
      if (sp.Has("heading")) {
        ASSIGN_OR_RETURN(ep.view.start_heading, sp.Num("heading"));
        have_heading = true;
      }
    } else {
      ASSIGN_OR_RETURN(int start, r.Viewpoint(sp_el, r.At("start_pano")));
      if (start != ep.view.start_viewpoint) {
        return absl::InvalidArgumentError(
            absl::StrCat(r.At("start_pano"), ": '", scene.viewpoint(start).id, "' differs from nav_steps[0]"));
      }
    }
  }
  if (!have_heading && r.Has("nav_camera")) {
    ASSIGN_OR_RETURN(simdjson::dom::element cam_el, r.Get("nav_camera"));
    simdjson::dom::array messages;
    simdjson::dom::element heading;
    if (!cam_el.at(0).at_key("message").get_array().get(messages) && messages.size() > 0 &&
        !messages.at(messages.size() - 1).at_key("heading").get(heading)) {
      ASSIGN_OR_RETURN(ep.view.start_heading, json::Number(heading, r.At("nav_camera[0].message[-1].heading")));
    }
  }
  ASSIGN_OR_RETURN(ep.goal.r2r_spl, r.OptNum("R2R_spl"));
  ASSIGN_OR_RETURN(ep.goal.r2r_oracle_spl, r.OptNum("R2R_oracle_spl"));
  return ep;
}

}  // namespace

absl::StatusOr<std::vector<Episode>> ParseEpisodes(absl::string_view json_text, absl::string_view source,
                                                   const World& world) {
  simdjson::dom::parser parser;
  ASSIGN_OR_RETURN(simdjson::dom::element doc, json::Parse(parser, json_text, source));
  ASSIGN_OR_RETURN(simdjson::dom::array items, json::Array(doc, absl::StrCat(source, ": top level")));
  std::vector<Episode> out;
  out.reserve(items.size());
  size_t i = 0;
  for (simdjson::dom::element item_el : items) {
    const std::string where = absl::StrCat(source, ": [", i++, "]");
    ASSIGN_OR_RETURN(simdjson::dom::object obj, json::Object(item_el, where));
    ASSIGN_OR_RETURN(const Scene* scene, SceneOf(obj, where, world));
    Reader r(obj, where, scene);
    if (r.Has("inst_idx")) {
      ASSIGN_OR_RETURN(Episode ep, ParseNdh(r, *scene));
      out.push_back(std::move(ep));
    } else if (r.Has("idx") && r.Has("nav_steps")) {
      ASSIGN_OR_RETURN(Episode ep, ParseCvdn(r, *scene));
      out.push_back(std::move(ep));
    } else {
      return absl::InvalidArgumentError(absl::StrCat(
          where, ": neither an NDH instance (inst_idx) nor a CVDN game (idx, nav_steps)"));
    }
  }
  return out;
}

absl::StatusOr<std::vector<Episode>> LoadEpisodes(const std::string& path, const World& world) {
  ASSIGN_OR_RETURN(std::string text, json::ReadFile(path));
  return ParseEpisodes(text, path, world);
}

std::vector<Episode> GameSetupEpisodes(const World& world) {
  std::vector<Episode> out;
  for (const auto& scene : world.scenes()) {
    const auto& tuples = world.TargetTuples(scene->scan());
    for (size_t i = 0; i < tuples.size(); ++i) {
      Episode ep;
      ep.view.kind = EpisodeKind::kGameSetup;
      ep.view.id = absl::StrCat(scene->scan(), "_", i);
      ep.view.scan = scene->scan();
      ep.view.target = tuples[i].target;
      ep.view.start_viewpoint = tuples[i].start_viewpoint;
      ep.view.start_heading = std::numbers::pi;
      ep.goal.end_viewpoints = tuples[i].end_viewpoints;
      ep.goal.end_region = tuples[i].end_region;
      out.push_back(std::move(ep));
    }
  }
  return out;
}

}  // namespace navchat::sim
