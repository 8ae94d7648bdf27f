#include "simulator/metrics.h"

#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <limits>

#include "absl/container/flat_hash_map.h"
#include "absl/status/status.h"
#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "nlohmann/json.hpp"
#include "simulator/json_util.h"
#include "simulator/planner.h"
#include "simulator/status_macros.h"

namespace navchat::sim {
namespace {

// Distance from `v` to the goal that success, nav error and SPL use.
double GoalDistance(const Scene& scene, const Episode& ep, int v, GoalKind goal) {
  switch (goal) {
    case GoalKind::kEndViewpoints:
      return DistanceToNearest(scene, v, ep.goal.end_viewpoints);
    case GoalKind::kPlannerPathEnd:
      return scene.Distance(v, ep.goal.planner_path.back());
    case GoalKind::kPlayerPathEnd:
      return scene.Distance(v, ep.goal.player_path.back());
    case GoalKind::kTrustedPathEnd:
      return scene.Distance(v, TrustedPath(ep).back());
  }
  return std::numeric_limits<double>::infinity();
}

bool HasPath(const Episode& ep, GoalKind goal) {
  switch (goal) {
    case GoalKind::kEndViewpoints: return true;
    case GoalKind::kPlannerPathEnd: return !ep.goal.planner_path.empty();
    case GoalKind::kPlayerPathEnd: return !ep.goal.player_path.empty();
    case GoalKind::kTrustedPathEnd: return !TrustedPath(ep).empty();
  }
  return false;
}

// Success within 3 m, and SPL: shortest / max(walked, shortest); a goal at the start is reached only by
// not moving (tasks/NDH/eval.py).
double Spl(bool success, double walked, double shortest) {
  if (!success) return 0;
  const double denom = std::max(walked, shortest);
  return denom > 0 ? shortest / denom : 1.0;
}

}  // namespace

const std::vector<int>& TrustedPath(const Episode& ep) {
  static const std::vector<int> kNone;
  const std::vector<int>& planner = ep.goal.planner_path;
  const std::vector<int>& player = ep.goal.player_path;
  if (planner.empty() || player.empty()) return kNone;
  return std::find(player.begin() + 1, player.end(), planner.back()) != player.end() ? player : planner;
}

std::string GoalKindName(GoalKind goal) {
  switch (goal) {
    case GoalKind::kEndViewpoints: return "end_panos";
    case GoalKind::kPlannerPathEnd: return "planner_path";
    case GoalKind::kPlayerPathEnd: return "player_path";
    case GoalKind::kTrustedPathEnd: return "trusted_path";
  }
  return "?";
}

absl::StatusOr<GoalKind> ParseGoalKind(absl::string_view name) {
  if (name == "end_panos") return GoalKind::kEndViewpoints;
  if (name == "planner_path") return GoalKind::kPlannerPathEnd;
  if (name == "player_path") return GoalKind::kPlayerPathEnd;
  if (name == "trusted_path") return GoalKind::kTrustedPathEnd;
  return absl::InvalidArgumentError(
      absl::StrCat("goal '", name, "': expected end_panos, planner_path, player_path or trusted_path"));
}

absl::StatusOr<ItemScore> ScoreTrajectory(const Scene& scene, const Episode& ep, std::span<const int> traj,
                                          GoalKind goal) {
  const std::string& id = ep.view.id;
  if (traj.empty()) return absl::InvalidArgumentError(absl::StrCat("inst_idx ", id, ": empty trajectory"));
  if (!HasPath(ep, goal)) {
    return absl::FailedPreconditionError(absl::StrCat("inst_idx ", id, ": the episode has no ",
                                                      goal == GoalKind::kPlayerPathEnd ? "player_path" : "planner_path",
                                                      goal == GoalKind::kTrustedPathEnd ? " and player_path" : "",
                                                      " to measure success against"));
  }
  const int start = ep.view.start_viewpoint;
  if (traj.front() != start) {
    return absl::InvalidArgumentError(absl::StrCat("inst_idx ", id, ": trajectory[0] is '",
                                                   scene.viewpoint(traj.front()).id, "', the episode starts at '",
                                                   scene.viewpoint(start).id, "'"));
  }
  std::string bad_moves;
  int num_bad = 0;
  ItemScore s;
  s.inst_idx = id;
  s.points = static_cast<int>(traj.size());
  for (size_t k = 1; k < traj.size(); ++k) {
    if (traj[k] == traj[k - 1]) continue;
    if (!scene.Adjacent(traj[k - 1], traj[k])) {
      if (num_bad++ < 5) {
        absl::StrAppend(&bad_moves, num_bad > 1 ? "; " : "", "step ", k, " '", scene.viewpoint(traj[k - 1]).id,
                        "' -> '", scene.viewpoint(traj[k]).id, "'");
      }
      continue;
    }
    s.path_length += scene.Distance(traj[k - 1], traj[k]);
  }
  if (num_bad > 0) {
    return absl::InvalidArgumentError(absl::StrCat("inst_idx ", id, ": ", num_bad,
                                                   " move(s) between non-adjacent viewpoints: ", bad_moves,
                                                   num_bad > 5 ? "; ..." : ""));
  }
  s.ceiling = DistanceToNearest(scene, start, ep.goal.end_viewpoints);
  s.shortest_length = GoalDistance(scene, ep, start, goal);
  if (!std::isfinite(s.ceiling) || !std::isfinite(s.shortest_length)) {
    return absl::FailedPreconditionError(absl::StrCat("inst_idx ", id, ": goal unreachable from the start"));
  }
  double best_end = std::numeric_limits<double>::infinity();
  s.oracle_nav_error = std::numeric_limits<double>::infinity();
  for (size_t k = 0; k < traj.size(); ++k) {
    const double to_end = DistanceToNearest(scene, traj[k], ep.goal.end_viewpoints);
    best_end = std::min(best_end, to_end);
    s.oracle_nav_error = std::min(s.oracle_nav_error, GoalDistance(scene, ep, traj[k], goal));
    if (k > 0 && k % kActionsPerQuestion == 0) s.gp_curve.push_back(s.ceiling - to_end);
    s.gp_per_point.push_back(s.ceiling - to_end);
  }
  const int final_vp = traj.back();
  s.goal_progress = s.ceiling - DistanceToNearest(scene, final_vp, ep.goal.end_viewpoints);
  s.gp_curve.push_back(s.goal_progress);
  s.oracle_goal_progress = s.ceiling - best_end;
  s.nav_error = GoalDistance(scene, ep, final_vp, goal);
  s.success = s.nav_error < kSuccessRadius;
  s.oracle_success = s.oracle_nav_error < kSuccessRadius;
  s.spl = Spl(s.success, s.path_length, s.shortest_length);
  if (ep.view.kind == EpisodeKind::kNdh && !ep.goal.planner_path.empty() && !ep.goal.player_path.empty()) {
    for (GoalKind g : {GoalKind::kPlannerPathEnd, GoalKind::kPlayerPathEnd, GoalKind::kTrustedPathEnd}) {
      PathGoalScore p;
      p.goal = g;
      p.shortest_length = GoalDistance(scene, ep, start, g);
      p.nav_error = GoalDistance(scene, ep, final_vp, g);
      p.oracle_nav_error = std::numeric_limits<double>::infinity();
      for (int v : traj) p.oracle_nav_error = std::min(p.oracle_nav_error, GoalDistance(scene, ep, v, g));
      p.success = p.nav_error < kSuccessRadius;
      p.oracle_success = p.oracle_nav_error < kSuccessRadius;
      p.spl = Spl(p.success, s.path_length, p.shortest_length);
      s.path_goals.push_back(p);
    }
  }
  return s;
}

absl::StatusOr<NdhItem> NdhItemOf(const ItemScore& s, GoalKind goal) {
  if (goal == GoalKind::kEndViewpoints) {
    return absl::InvalidArgumentError("NDH success is measured against planner_path, player_path or trusted_path");
  }
  const PathGoalScore* at = nullptr;
  const PathGoalScore* planner = nullptr;
  for (const PathGoalScore& p : s.path_goals) {
    if (p.goal == goal) at = &p;
    if (p.goal == GoalKind::kPlannerPathEnd) planner = &p;
  }
  if (at == nullptr || planner == nullptr) {
    return absl::FailedPreconditionError(absl::StrCat("inst_idx ", s.inst_idx, ": no ", GoalKindName(goal),
                                                      " score (not an NDH instance with planner and player paths)"));
  }
  NdhItem n;
  n.inst_idx = s.inst_idx;
  n.dist_to_end_reduction = s.goal_progress;
  n.length = s.path_length;
  n.nav_error = at->nav_error;
  n.oracle_error = at->oracle_nav_error;
  n.shortest_length = at->shortest_length;
  n.success = at->success;
  n.oracle_success = at->oracle_success;
  n.spl = at->spl;
  n.oracle_path_success = planner->oracle_success;
  return n;
}

NdhSummary SummarizeNdh(std::span<const NdhItem> items) {
  NdhSummary m;
  m.instances = static_cast<int>(items.size());
  if (items.empty()) return m;
  for (const NdhItem& s : items) {
    m.length += s.length;
    m.nav_error += s.nav_error;
    m.oracle_error += s.oracle_error;
    m.success_rate += s.success;
    m.oracle_success_rate += s.oracle_success;
    m.oracle_path_success_rate += s.oracle_path_success;
    m.spl += s.spl;
    m.dist_to_end_reduction += s.dist_to_end_reduction;
  }
  const double n = static_cast<double>(items.size());
  for (double* v : {&m.length, &m.nav_error, &m.oracle_error, &m.success_rate, &m.oracle_success_rate,
                    &m.oracle_path_success_rate, &m.spl, &m.dist_to_end_reduction}) {
    *v /= n;
  }
  return m;
}

namespace {
nlohmann::json IdJson(const std::string& id, bool numeric) {
  int64_t n;
  if (numeric && !id.empty() && id.size() < 18 && std::all_of(id.begin(), id.end(), [](char c) { return c >= '0' && c <= '9'; }) &&
      absl::SimpleAtoi(id, &n)) {
    return n;
  }
  return id;
}
}  // namespace

std::string NdhScoresJson(GoalKind goal, std::span<const NdhItem> items) {
  const NdhSummary m = SummarizeNdh(items);
  nlohmann::json rows = nlohmann::json::array();
  for (const NdhItem& s : items) {
    rows.push_back({{"inst_idx", IdJson(s.inst_idx, true)},
                    {"dist_to_end_reduction", s.dist_to_end_reduction},
                    {"nav_error", s.nav_error},
                    {"oracle_error", s.oracle_error},
                    {"success", s.success},
                    {"oracle_success", s.oracle_success},
                    {"oracle_path_success", s.oracle_path_success},
                    {"spl", s.spl},
                    {"length", s.length},
                    {"shortest_path_length", s.shortest_length}});
  }
  // The summary's keys are eval.py's score_summary's, "oracle error" added.
  nlohmann::json summary = {{"instances", m.instances},
                            {"dist_to_end_reduction", m.dist_to_end_reduction},
                            {"nav_error", m.nav_error},
                            {"oracle_error", m.oracle_error},
                            {"success_rate", m.success_rate},
                            {"oracle success_rate", m.oracle_success_rate},
                            {"oracle path_success_rate", m.oracle_path_success_rate},
                            {"spl", m.spl},
                            {"length", m.length}};
  return nlohmann::json{{"goal", GoalKindName(goal)}, {"summary", summary}, {"items", rows}}.dump(1) + "\n";
}

Summary Summarize(std::span<const ItemScore> items) {
  Summary m;
  m.scored = static_cast<int>(items.size());
  if (items.empty()) return m;
  for (const ItemScore& s : items) {
    m.goal_progress += s.goal_progress;
    m.oracle_goal_progress += s.oracle_goal_progress;
    m.ceiling += s.ceiling;
    m.nav_error += s.nav_error;
    m.oracle_nav_error += s.oracle_nav_error;
    m.path_length += s.path_length;
    m.success_rate += s.success;
    m.oracle_success_rate += s.oracle_success;
    m.spl += s.spl;
  }
  const double n = static_cast<double>(items.size());
  for (double* v : {&m.goal_progress, &m.oracle_goal_progress, &m.ceiling, &m.nav_error, &m.oracle_nav_error,
                    &m.path_length, &m.success_rate, &m.oracle_success_rate, &m.spl}) {
    *v /= n;
  }
  return m;
}

absl::StatusOr<std::vector<ResultEntry>> ParseResults(absl::string_view text, absl::string_view source) {
  simdjson::dom::parser parser;
  ASSIGN_OR_RETURN(simdjson::dom::element doc, json::Parse(parser, text, source));
  ASSIGN_OR_RETURN(simdjson::dom::array items, json::Array(doc, absl::StrCat(source, ": top level")));
  std::vector<ResultEntry> out;
  size_t i = 0;
  for (simdjson::dom::element item_el : items) {
    const std::string where = absl::StrCat(source, ": [", i++, "]");
    ASSIGN_OR_RETURN(simdjson::dom::object item, json::Object(item_el, where));
    ResultEntry entry;
    ASSIGN_OR_RETURN(simdjson::dom::element id_el, json::Field(item, "inst_idx", where));
    int64_t id_num;
    if (!id_el.get_int64().get(id_num)) {
      entry.inst_idx = absl::StrCat(id_num);
    } else {
      ASSIGN_OR_RETURN(absl::string_view id, json::String(id_el, absl::StrCat(where, ".inst_idx")));
      entry.inst_idx = std::string(id);
    }
    ASSIGN_OR_RETURN(simdjson::dom::element traj_el, json::Field(item, "trajectory", where));
    const std::string twhere = absl::StrCat(where, ".trajectory");
    ASSIGN_OR_RETURN(simdjson::dom::array traj, json::Array(traj_el, twhere));
    size_t k = 0;
    for (simdjson::dom::element p_el : traj) {
      const std::string pwhere = absl::StrCat(twhere, "[", k++, "]");
      ASSIGN_OR_RETURN(simdjson::dom::array p, json::Array(p_el, pwhere));
      if (p.size() < 1 || p.size() > 3) {
        return absl::InvalidArgumentError(absl::StrCat(pwhere, ": expected [viewpoint, heading, elevation]"));
      }
      TrajectoryPoint point;
      ASSIGN_OR_RETURN(absl::string_view vp, json::String(p.at(0), absl::StrCat(pwhere, "[0]")));
      point.viewpoint = std::string(vp);
      if (p.size() > 1) {
        ASSIGN_OR_RETURN(point.heading, json::Number(p.at(1), absl::StrCat(pwhere, "[1]")));
      }
      if (p.size() > 2) {
        ASSIGN_OR_RETURN(point.elevation, json::Number(p.at(2), absl::StrCat(pwhere, "[2]")));
      }
      entry.trajectory.push_back(std::move(point));
    }
    out.push_back(std::move(entry));
  }
  return out;
}

absl::StatusOr<std::vector<ResultEntry>> ReadResults(const std::string& path) {
  ASSIGN_OR_RETURN(std::string text, json::ReadFile(path));
  return ParseResults(text, path);
}

std::string ResultsToJson(std::span<const ResultEntry> results, bool numeric_ids) {
  nlohmann::json out = nlohmann::json::array();
  for (const ResultEntry& r : results) {
    nlohmann::json traj = nlohmann::json::array();
    for (const TrajectoryPoint& p : r.trajectory) traj.push_back({p.viewpoint, p.heading, p.elevation});
    out.push_back({{"inst_idx", IdJson(r.inst_idx, numeric_ids)}, {"trajectory", std::move(traj)}});
  }
  return out.dump();
}

absl::Status WriteFileAtomically(const std::string& path, absl::string_view contents) {
  // A name of its own per writer, so two processes or threads writing `path` never share a temp file.
  static std::atomic<uint64_t> counter{0};
  const std::string tmp = absl::StrCat(path, ".tmp.", ::getpid(), ".", counter++);
  {
    std::ofstream out(tmp, std::ios::binary | std::ios::trunc);
    if (!out) return absl::PermissionDeniedError(absl::StrCat(path, ": cannot write (", tmp, ")"));
    out.write(contents.data(), static_cast<std::streamsize>(contents.size()));
    out.flush();
    if (!out) {
      std::remove(tmp.c_str());
      return absl::DataLossError(absl::StrCat(path, ": write failed"));
    }
  }
  std::error_code ec;
  std::filesystem::rename(tmp, path, ec);
  if (ec) {
    std::remove(tmp.c_str());
    return absl::DataLossError(absl::StrCat(path, ": rename failed: ", ec.message()));
  }
  return absl::OkStatus();
}

absl::Status WriteResults(const std::string& path, std::span<const ResultEntry> results, bool numeric_ids) {
  return WriteFileAtomically(path, ResultsToJson(results, numeric_ids));
}

ScoreReport ScoreResults(const World& world, std::span<const Episode> episodes, std::span<const ResultEntry> results,
                         GoalKind goal) {
  ScoreReport report;
  absl::flat_hash_map<std::string, const Episode*> by_id;
  for (const Episode& ep : episodes) by_id.emplace(ep.view.id, &ep);
  absl::flat_hash_map<std::string, int> seen;
  for (size_t i = 0; i < results.size(); ++i) {
    const ResultEntry& r = results[i];
    auto fail = [&](std::string message) {
      report.errors.push_back({r.inst_idx, absl::StrCat("results[", i, "]: ", message)});
      ++report.summary.invalid;
    };
    auto [it, fresh] = seen.emplace(r.inst_idx, static_cast<int>(i));
    if (!fresh) {
      fail(absl::StrCat("inst_idx ", r.inst_idx, " repeats results[", it->second, "]"));
      continue;
    }
    auto ep_it = by_id.find(r.inst_idx);
    if (ep_it == by_id.end()) {
      fail(absl::StrCat("inst_idx ", r.inst_idx, " is not an episode of the given file"));
      continue;
    }
    const Episode& ep = *ep_it->second;
    const Scene* scene = world.Find(ep.view.scan);
    std::vector<int> traj;
    bool ok = true;
    for (size_t k = 0; k < r.trajectory.size() && ok; ++k) {
      std::optional<int> v = scene->Find(r.trajectory[k].viewpoint);
      if (!v || !scene->viewpoint(*v).included) {
        fail(absl::StrCat("inst_idx ", r.inst_idx, ": trajectory[", k, "]: unknown viewpoint '",
                          r.trajectory[k].viewpoint, "' in scan ", ep.view.scan));
        ok = false;
      } else {
        traj.push_back(*v);
      }
    }
    if (!ok) continue;
    absl::StatusOr<ItemScore> score = ScoreTrajectory(*scene, ep, traj, goal);
    if (!score.ok()) {
      fail(std::string(score.status().message()));
      continue;
    }
    report.items.push_back(*std::move(score));
  }
  for (const Episode& ep : episodes) {
    if (!seen.contains(ep.view.id)) {
      report.errors.push_back({ep.view.id, absl::StrCat("inst_idx ", ep.view.id, ": no trajectory in the results")});
      ++report.summary.missing;
    }
  }
  const int invalid = report.summary.invalid, missing = report.summary.missing;
  report.summary = Summarize(report.items);
  report.summary.invalid = invalid;
  report.summary.missing = missing;
  return report;
}

}  // namespace navchat::sim
