#include "simulator/episode_gen.h"

#include <cmath>
#include <map>
#include <numbers>

#include "absl/strings/str_cat.h"
#include "nlohmann/json.hpp"
#include "simulator/catalogue.h"
#include "simulator/planner.h"
#include "simulator/scripted.h"

namespace navchat::sim {

std::vector<TargetTuple> RecipeTargetTuples(const Scene& scene, int min_rooms, bool cvdn_targets_only) {
  std::vector<TargetTuple> out;
  for (const ObjectPlacement& object : scene.objects()) {
    if (static_cast<int>(object.rooms.size()) < min_rooms) continue;
    if (cvdn_targets_only && (ObjectIndex(object.category) < 0 || ObjectIndex(object.category) >= kNumCvdnTargets)) continue;
    int start = -1;
    double best = -1;
    for (int s = 0; s < scene.num_viewpoints(); ++s) {
      if (!scene.viewpoint(s).included) continue;
      double sum = 0;
      bool reachable = true;
      for (int r : object.rooms) {
        int nearest = 0;
        for (int e : scene.rooms()[r].viewpoints) {
          const int nodes = scene.PathNodes(s, e);
          if (nodes > 0 && (nearest == 0 || nodes < nearest)) nearest = nodes;
        }
        if (nearest == 0) reachable = false;
        sum += static_cast<double>(nearest) * nearest;
      }
      if (reachable && std::sqrt(sum) > best) best = std::sqrt(sum), start = s;  // strict: the first maximum
    }
    if (start < 0) continue;
    for (int r : object.rooms) {
      const Room& room = scene.rooms()[r];
      if (std::find(room.viewpoints.begin(), room.viewpoints.end(), start) != room.viewpoints.end()) continue;
      TargetTuple t{object.category, start, room.region, {}, {}};
      for (int e : room.viewpoints) {
        if (scene.PathNodes(start, e) > 0) {
          t.end_viewpoints.push_back(e);
          t.end_hops.push_back(scene.PathNodes(start, e));
        }
      }
      if (t.end_hops.empty()) continue;
      const int nearest = *std::min_element(t.end_hops.begin(), t.end_hops.end());
      if (nearest >= 4 && nearest <= 35) out.push_back(std::move(t));
    }
  }
  return out;
}

namespace {

nlohmann::json Ids(const Scene& scene, const std::vector<int>& path) {
  nlohmann::json out = nlohmann::json::array();
  for (int v : path) out.push_back(scene.viewpoint(v).id);
  return out;
}


// One CVDN game of set-up `t`: the shortest-path navigator from the start, the scripted questioner's
// question at the start and then every 3-6 hops (from `game_hash`), the scripted guide's answers, and with
// `arrival` a last exchange where the path ends in the goal room.
nlohmann::json ScriptedGame(const Scene& scene, const TargetTuple& t, int idx, uint64_t game_hash, double start_heading,
                            const ScriptedQuestioner& questioner, const ScriptedGuide& guide, bool arrival) {
  const std::vector<int> path = scene.Path(t.start_viewpoint, *PlannerEnd(scene, t.start_viewpoint, t.end_viewpoints));
  nlohmann::json dialog = nlohmann::json::array();
  int at = 0, turn = 0;
  while (at + 1 < static_cast<int>(path.size())) {
    const double heading = at == 0 ? start_heading : HeadingTo(scene, path[at - 1], path[at]);
    const int view = ViewIndex(HeadingStep(heading), 1);
    const std::string question = questioner.Ask(scene, path[at], view, t.target, turn);
    const std::vector<int> plan = PlannerPath(scene, path[at], t.end_viewpoints);
    dialog.push_back({{"nav_idx", at}, {"role", "navigator"}, {"message", question}});
    dialog.push_back({{"nav_idx", at},
                      {"role", "oracle"},
                      {"message", guide.Answer(scene, path[at], heading, plan, t.target, t.end_viewpoints, question)}});
    at += 3 + static_cast<int>((game_hash >> (8 + 2 * (turn % 8))) % 4);
    ++turn;
  }
  // The arrival exchange: asked in the goal room, the guide says so, and the navigator stops there (a
  // navigator trained on these games learns to stop when told it has arrived).
  if (const int last = static_cast<int>(path.size()) - 1; arrival && last > 0) {
    const double heading = HeadingTo(scene, path[last - 1], path[last]);
    const std::string question = questioner.Ask(scene, path[last], ViewIndex(HeadingStep(heading), 1), t.target, turn);
    const std::vector<int> plan = PlannerPath(scene, path[last], t.end_viewpoints);
    dialog.push_back({{"nav_idx", last}, {"role", "navigator"}, {"message", question}});
    dialog.push_back({{"nav_idx", last},
                      {"role", "oracle"},
                      {"message", guide.Answer(scene, path[last], heading, plan, t.target, t.end_viewpoints, question)}});
  }
  return {{"idx", idx},
          {"scan", scene.scan()},
          {"target", t.target},
          {"start_pano", {{"pano", scene.viewpoint(t.start_viewpoint).id}, {"heading", start_heading}, {"elevation", 0.0}}},
          {"end_panos", Ids(scene, t.end_viewpoints)},
          {"nav_steps", Ids(scene, path)},
          {"planner_nav_steps", Ids(scene, PlannerPath(scene, t.start_viewpoint, t.end_viewpoints))},
          {"dialog_history", dialog}};
}

}  // namespace

absl::StatusOr<GeneratedGames> GenerateGames(const World& world, const std::vector<std::string>& scans,
                                             const std::vector<std::string>& split_of, uint64_t seed,
                                             double val_seen_fraction) {
  GeneratedGames out;
  nlohmann::json tuples = nlohmann::json::object();
  std::map<std::string, nlohmann::json> games;
  for (const char* split : {"train", "val_seen", "val_unseen", "test"}) games[split] = nlohmann::json::array();
  const ScriptedGuide guide(seed);
  const ScriptedQuestioner questioner(seed);
  int idx = 0;
  for (size_t i = 0; i < scans.size(); ++i) {
    const Scene* scene = world.Find(scans[i]);
    if (scene == nullptr) return absl::NotFoundError(absl::StrCat("scan ", scans[i], " is not loaded"));
    nlohmann::json rows = nlohmann::json::array();
    const std::vector<TargetTuple> setups = RecipeTargetTuples(*scene, /*min_rooms=*/2, /*cvdn_targets_only=*/true);
    for (size_t k = 0; k < setups.size(); ++k) {
      const TargetTuple& t = setups[k];
      // Only games an agent can finish with actions: some goal viewpoints may lie behind nearer ones
      // in the same direction, which `forward` never reaches.
      if (!std::isfinite(ForwardDistances(*scene, t.end_viewpoints)[t.start_viewpoint])) continue;
      rows.push_back({t.target, scene->viewpoint(t.start_viewpoint).id, t.end_region, Ids(*scene, t.end_viewpoints),
                      t.end_hops});
      const uint64_t game_hash = seed * 0x9E3779B97F4A7C15ull + static_cast<uint64_t>(idx) * 0xBF58476D1CE4E5B9ull;
      const int heading_step = static_cast<int>((game_hash >> 20) % kHeadingSteps);
      const std::string& split = split_of[i] == "train" && static_cast<double>((game_hash >> 40) % 1000) <
                                                              val_seen_fraction * 1000
                                     ? std::string("val_seen")
                                     : split_of[i];
      games[split].push_back(ScriptedGame(*scene, t, idx++, game_hash, heading_step * kAngleStep, questioner, guide, false));
    }
    tuples[scans[i]] = rows;
  }
  out.target_tuples = tuples.dump();
  for (auto& [split, list] : games) out.split_files.emplace_back(split, list.dump());
  return out;
}

absl::StatusOr<ScriptedGames> ScriptGames(const World& world, const std::map<std::string, std::string>& split_of_scan,
                                         const ScriptOptions& options) {
  if (options.games_per_setup < 1 || options.games_per_setup > 100) {
    return absl::InvalidArgumentError(absl::StrCat("games per set-up: ", options.games_per_setup, ", expected 1..100"));
  }
  if (options.val_seen_fraction < 0 || options.val_seen_fraction > 1) {
    return absl::InvalidArgumentError(absl::StrCat("val_seen fraction: ", options.val_seen_fraction, ", expected 0..1"));
  }
  ScriptedGames out;
  std::map<std::string, nlohmann::json> games;
  for (const char* split : {"train", "val_seen", "val_unseen", "test"}) games[split] = nlohmann::json::array();
  int idx = 0;
  for (const std::shared_ptr<const Scene>& scene_ptr : world.scenes()) {
    const Scene& scene = *scene_ptr;
    auto split_it = split_of_scan.find(scene.scan());
    if (split_it == split_of_scan.end()) {
      ++out.houses_without_split;
      continue;
    }
    const std::vector<TargetTuple>& setups = world.TargetTuples(scene.scan());
    for (size_t k = 0; k < setups.size(); ++k) {
      const TargetTuple& t = setups[k];
      ++out.setups;
      const std::string where = absl::StrCat("scan ", scene.scan(), " set-up ", k, " (", t.target, ")");
      if (t.start_viewpoint < 0 || t.end_viewpoints.empty()) {
        out.dropped.push_back(absl::StrCat(where, ": no start or no goal viewpoint in the graph"));
        continue;
      }
      if (!std::isfinite(ForwardDistances(scene, t.end_viewpoints)[t.start_viewpoint])) {
        out.dropped.push_back(absl::StrCat(where, ": the goal room cannot be reached with actions from the start"));
        continue;
      }
      // A set-up's games stay in one split: held-out val_seen set-ups are never trained on.
      uint64_t setup_hash = 14695981039346656037ull ^ (options.seed * 0x9E3779B97F4A7C15ull);  // FNV-1a: stable
      for (char ch : absl::StrCat(scene.scan(), "/", k)) setup_hash = (setup_hash ^ static_cast<uint8_t>(ch)) * 1099511628211ull;
      std::string split = split_it->second;
      if (split == "train" && static_cast<double>((setup_hash >> 17) % 1000) < options.val_seen_fraction * 1000) {
        split = "val_seen";
      }
      if (!games.contains(split)) continue;
      for (int v = 0; v < options.games_per_setup; ++v) {
        // Each variant its own schedule, start heading and wording.
        const uint64_t game_hash = (options.seed + static_cast<uint64_t>(v) * 0x632BE59BD9B4E019ull) * 0x9E3779B97F4A7C15ull +
                                   static_cast<uint64_t>(idx) * 0xBF58476D1CE4E5B9ull;
        const ScriptedQuestioner questioner(options.seed + static_cast<uint64_t>(v));
        const ScriptedGuide guide(options.seed + static_cast<uint64_t>(v));
        const int heading_step = static_cast<int>((game_hash >> 20) % kHeadingSteps);
        games[split].push_back(ScriptedGame(scene, t, idx++, game_hash, heading_step * kAngleStep, questioner, guide,
                                            options.arrival_exchange));
        ++out.games[split];
      }
    }
  }
  for (auto& [split, list] : games) out.split_files.emplace_back(split, list.dump());
  return out;
}

}  // namespace navchat::sim
