// navchat: the command line. Every subcommand prints JSON, one object per line.
#include <sys/wait.h>
#include <unistd.h>

#include <cstdio>
#include <filesystem>
#include <map>
#include <set>
#include <functional>
#include <fstream>
#include <iostream>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "CLI/CLI.hpp"
#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_split.h"
#include "nlohmann/json.hpp"
#include "clients/launcher.h"
#include "clients/map_render.h"
#include "clients/data_commands.h"
#include "clients/demo.h"
#include "clients/human_commands.h"
#include "clients/play_commands.h"
#include "clients/plot.h"
#include "simulator/bleu.h"
#include "simulator/house_gen.h"
#include "simulator/json_util.h"
#include "simulator/world_stats.h"
#include "simulator/episode.h"
#include "simulator/episode_gen.h"
#include "simulator/metrics.h"
#include "simulator/nav_state.h"
#include "simulator/planner.h"
#include "rpc/serve.h"
#include "simulator/sample_world.h"
#include "simulator/status_macros.h"
#include "simulator/world.h"

namespace navchat::cli {
namespace {

using nlohmann::json;
namespace sim = navchat::sim;

constexpr int kExitError = 1;
constexpr int kExitPartial = 3;  // score: some items invalid or missing

struct DataFlags {
  std::string data;          // a data root: matterport/connectivity and cvdn/ (real or generated)
  std::string connectivity;  // empty: the built-in sample
  std::string annotations;
  std::vector<std::string> scans;
  void Add(CLI::App* cmd) {
    cmd->add_option("--data", data,
                    "data root holding matterport/connectivity/ and cvdn/ (../shared/data, or a generated world)");
    cmd->add_option("--connectivity", connectivity,
                    "Matterport connectivity directory (<scan>_connectivity.json); default: the built-in sample");
    cmd->add_option("--annotations", annotations,
                    "CVDN annotation directory (house_region_to_panorama.json, house_obj_regions.json, ...)");
    cmd->add_option("--scans", scans, "only these scans")->delimiter(',');
  }
  bool builtin() const { return connectivity.empty() && data.empty(); }
  absl::StatusOr<std::shared_ptr<const sim::World>> Load() const {
    if (!data.empty()) {
      if (!connectivity.empty() || !annotations.empty()) {
        return absl::InvalidArgumentError("--data replaces --connectivity and --annotations; give one or the other");
      }
      return sim::LoadWorld({.connectivity_dir = data + "/matterport/connectivity",
                             .annotations_dir = data + "/cvdn",
                             .scans = scans});
    }
    if (builtin()) {
      if (!annotations.empty() || !scans.empty()) {
        return absl::InvalidArgumentError("--annotations and --scans need --connectivity");
      }
      return sim::LoadWorldFromFiles(sim::SampleWorldFiles().world);
    }
    return sim::LoadWorld({.connectivity_dir = connectivity, .annotations_dir = annotations, .scans = scans});
  }
};

absl::StatusOr<std::vector<sim::Episode>> LoadEpisodesOrSample(const std::string& path, const DataFlags& data,
                                                               const sim::World& world) {
  if (!path.empty()) return sim::LoadEpisodes(path, world);
  if (!data.builtin()) return absl::InvalidArgumentError("--episodes is required with --connectivity");
  return sim::ParseEpisodes(sim::SampleWorldFiles().episodes_json, "built-in sample games", world);
}

void Print(const json& j) { std::cout << j.dump() << '\n'; }

int Fail(const absl::Status& status) {
  std::cerr << "navchat: " << status.message() << '\n';
  return kExitError;
}

json Ids(const sim::Scene& scene, const std::vector<int>& path) {
  json out = json::array();
  for (int v : path) out.push_back(scene.viewpoint(v).id);
  return out;
}

int RunScenes(const DataFlags& data) {
  auto world = data.Load();
  if (!world.ok()) return Fail(world.status());
  json total = {{"scans", 0}, {"viewpoints", 0}, {"included", 0}, {"edges", 0}, {"isolated", 0},
                {"rooms", 0}, {"objects", 0}, {"game_setups", 0}};
  for (const auto& scene : (*world)->scenes()) {
    int isolated = 0;
    for (int i = 0; i < scene->num_viewpoints(); ++i) {
      if (scene->viewpoint(i).included && scene->Neighbors(i).empty()) ++isolated;
    }
    json row = {{"scan", scene->scan()},
                {"viewpoints", scene->num_viewpoints()},
                {"included", scene->num_included()},
                {"edges", scene->num_edges()},
                {"isolated", isolated},
                {"floors", scene->num_floors()},
                {"rooms", scene->rooms().size()},
                {"objects", scene->objects().size()},
                {"game_setups", (*world)->TargetTuples(scene->scan()).size()}};
    Print(row);
    total["scans"] = total["scans"].get<int>() + 1;
    for (const char* key : {"viewpoints", "included", "edges", "isolated", "rooms", "objects", "game_setups"}) {
      total[key] = total[key].get<long>() + row[key].get<long>();
    }
  }
  Print({{"total", total}});
  return 0;
}

int RunPlanner(const DataFlags& data, const std::string& episodes_path, int hops) {
  if (hops < 1) return Fail(absl::InvalidArgumentError("--hops must be at least 1"));
  auto world = data.Load();
  if (!world.ok()) return Fail(world.status());
  auto episodes = LoadEpisodesOrSample(episodes_path, data, **world);
  if (!episodes.ok()) return Fail(episodes.status());
  for (const sim::Episode& ep : *episodes) {
    const sim::Scene& scene = *(*world)->Find(ep.view.scan);
    const std::vector<int> path = sim::PlannerPath(scene, ep.view.start_viewpoint, ep.goal.end_viewpoints, hops);
    json row = {{"inst_idx", ep.view.id}, {"planner_path", Ids(scene, path)}};
    if (path.empty()) row["error"] = "no end viewpoint is reachable from the start";
    Print(row);
  }
  return 0;
}

json StateJson(const sim::NavState& s) {
  const sim::Scene& scene = s.scene();
  json nav = json::array();
  for (const sim::NavigableEntry& e : s.Navigable()) nav.push_back(scene.viewpoint(e.viewpoint).id);
  return {{"viewpoint", scene.viewpoint(s.viewpoint()).id}, {"heading", s.heading()}, {"elevation", s.elevation()},
          {"view_index", s.view_index()}, {"navigable", nav}, {"stopped", s.stopped()}};
}

int RunWalk(const DataFlags& data, const std::string& scan, const std::string& viewpoint, double heading,
            double elevation, const std::string& actions) {
  auto world = data.Load();
  if (!world.ok()) return Fail(world.status());
  const sim::Scene* scene = (*world)->Find(scan);
  if (scene == nullptr) return Fail(absl::NotFoundError(absl::StrCat("--scan: scan '", scan, "' is not loaded")));
  std::optional<int> vp = scene->Find(viewpoint);
  if (!vp) {
    return Fail(absl::NotFoundError(absl::StrCat("--viewpoint: unknown viewpoint '", viewpoint, "' in scan ", scan)));
  }
  std::vector<sim::Action> parsed;
  int k = 0;
  for (absl::string_view name : absl::StrSplit(actions, ',', absl::SkipEmpty())) {
    auto a = sim::ParseAction(name);
    if (!a.ok()) return Fail(absl::InvalidArgumentError(absl::StrCat("--actions[", k, "]: ", a.status().message())));
    parsed.push_back(*a);
    ++k;
  }
  auto state = sim::NavState::Start(scene, *vp, heading, elevation);
  if (!state.ok()) return Fail(state.status());
  json first = StateJson(*state);
  first["step"] = 0;
  Print(first);
  for (size_t i = 0; i < parsed.size(); ++i) {
    absl::Status st = state->Apply(parsed[i]);
    if (!st.ok()) {
      return Fail(absl::Status(st.code(), absl::StrCat("--actions[", i, "] ", sim::ActionName(parsed[i]), ": ", st.message())));
    }
    json row = StateJson(*state);
    row["step"] = i + 1;
    row["action"] = std::string(sim::ActionName(parsed[i]));
    Print(row);
  }
  return 0;
}

json ScoreJson(const sim::ItemScore& s) {
  return {{"inst_idx", s.inst_idx}, {"goal_progress", s.goal_progress}, {"oracle_goal_progress", s.oracle_goal_progress},
          {"ceiling", s.ceiling}, {"nav_error", s.nav_error}, {"oracle_nav_error", s.oracle_nav_error},
          {"success", s.success}, {"oracle_success", s.oracle_success}, {"spl", s.spl},
          {"path_length", s.path_length}, {"shortest_length", s.shortest_length}, {"points", s.points},
          {"gp_curve", s.gp_curve}};
}

json NdhItemJson(const sim::NdhItem& s) {
  return {{"inst_idx", s.inst_idx}, {"dist_to_end_reduction", s.dist_to_end_reduction}, {"nav_error", s.nav_error},
          {"oracle_error", s.oracle_error}, {"success", s.success}, {"oracle_success", s.oracle_success},
          {"oracle_path_success", s.oracle_path_success}, {"spl", s.spl}, {"length", s.length},
          {"shortest_path_length", s.shortest_length}};
}

// navchat score --task ndh: the CVDN leaderboard's NDH figures (tasks/NDH/eval.py), success against
// `goal`'s last viewpoint; `out`: the file navchat eval --task ndh writes as ndh_<condition>.json.
int RunScoreNdh(const sim::World& world, const std::vector<sim::Episode>& episodes,
                const std::vector<sim::ResultEntry>& results, sim::GoalKind goal, const std::string& out) {
  if (goal == sim::GoalKind::kEndViewpoints) {
    return Fail(absl::InvalidArgumentError("--task ndh: --goal is planner_path, player_path or trusted_path"));
  }
  sim::ScoreReport report = sim::ScoreResults(world, episodes, results, sim::GoalKind::kEndViewpoints);
  std::vector<sim::NdhItem> items;
  for (const sim::ItemScore& s : report.items) {
    absl::StatusOr<sim::NdhItem> item = sim::NdhItemOf(s, goal);
    if (!item.ok()) {
      report.errors.push_back({s.inst_idx, std::string(item.status().message())});
      continue;
    }
    Print(NdhItemJson(*item));
    items.push_back(*std::move(item));
  }
  for (const sim::ItemError& e : report.errors) Print({{"inst_idx", e.inst_idx}, {"error", e.message}});
  const sim::NdhSummary m = sim::SummarizeNdh(items);
  Print({{"summary",
          {{"task", "ndh"}, {"goal", sim::GoalKindName(goal)}, {"instances", m.instances},
           {"invalid", report.summary.invalid}, {"missing", report.summary.missing},
           {"dist_to_end_reduction", m.dist_to_end_reduction}, {"nav_error", m.nav_error},
           {"oracle_error", m.oracle_error}, {"success_rate", m.success_rate},
           {"oracle success_rate", m.oracle_success_rate}, {"oracle path_success_rate", m.oracle_path_success_rate},
           {"spl", m.spl}, {"length", m.length}}}});
  if (!out.empty()) {
    if (absl::Status st = sim::WriteFileAtomically(out, sim::NdhScoresJson(goal, items)); !st.ok()) return Fail(st);
  }
  return report.errors.empty() ? 0 : kExitPartial;
}

int RunScore(const DataFlags& data, const std::string& episodes_path, const std::string& results_path,
             std::string goal_name, const std::string& task, const std::string& out) {
  if (task != "game" && task != "ndh") return Fail(absl::InvalidArgumentError(absl::StrCat("--task '", task, "': expected game or ndh")));
  if (goal_name.empty()) goal_name = task == "ndh" ? "planner_path" : "end_panos";
  auto goal = sim::ParseGoalKind(goal_name);
  if (!goal.ok()) return Fail(goal.status());
  if (task == "game" && !out.empty()) return Fail(absl::InvalidArgumentError("--out: only with --task ndh"));
  auto world = data.Load();
  if (!world.ok()) return Fail(world.status());
  auto episodes = LoadEpisodesOrSample(episodes_path, data, **world);
  if (!episodes.ok()) return Fail(episodes.status());
  auto results = sim::ReadResults(results_path);
  if (!results.ok()) return Fail(results.status());
  if (task == "ndh") return RunScoreNdh(**world, *episodes, *results, *goal, out);
  sim::ScoreReport report = sim::ScoreResults(**world, *episodes, *results, *goal);
  for (const sim::ItemScore& s : report.items) Print(ScoreJson(s));
  for (const sim::ItemError& e : report.errors) Print({{"inst_idx", e.inst_idx}, {"error", e.message}});
  const sim::Summary& m = report.summary;
  Print({{"summary",
          {{"goal", goal_name}, {"scored", m.scored}, {"invalid", m.invalid}, {"missing", m.missing},
           {"goal_progress", m.goal_progress}, {"oracle_goal_progress", m.oracle_goal_progress},
           {"ceiling", m.ceiling}, {"nav_error", m.nav_error}, {"oracle_nav_error", m.oracle_nav_error},
           {"success_rate", m.success_rate}, {"oracle_success_rate", m.oracle_success_rate}, {"spl", m.spl},
           {"path_length", m.path_length}}}});
  return report.errors.empty() ? 0 : kExitPartial;
}

absl::StatusOr<std::vector<std::vector<std::string>>> ReadSentences(const std::string& path) {
  std::ifstream in(path);
  if (!in) return absl::NotFoundError(absl::StrCat(path, ": cannot open file"));
  std::vector<std::vector<std::string>> out;
  std::string line;
  while (std::getline(in, line)) out.push_back(sim::SplitSentence(line));
  return out;
}

int RunPlot(const std::string& series_path, const std::string& progress, const std::string& title,
            const std::string& xlabel, const std::string& out) {
  if (series_path.empty() == progress.empty()) return Fail(absl::InvalidArgumentError("plot: give --series or --progress"));
  if (!progress.empty()) {
    if (absl::Status st = clients::WriteTrainingCurve(progress, out); !st.ok()) return Fail(st);
    Print({{"written", out}});
    return 0;
  }
  absl::StatusOr<std::string> text = sim::json::ReadFile(series_path);
  if (!text.ok()) return Fail(text.status());
  const json j = json::parse(*text, nullptr, false);
  if (j.is_discarded() || !j.is_object()) {
    return Fail(absl::InvalidArgumentError(absl::StrCat(series_path, ": not a JSON object of series")));
  }
  std::vector<clients::PlotSeries> series;
  try {
    for (const auto& [name, v] : j.items()) {
      clients::PlotSeries s{name};
      if (v.is_array()) {
        s.y = v.get<std::vector<double>>();
      } else {
        s.x = v.at("x").get<std::vector<double>>();
        s.y = v.at("y").get<std::vector<double>>();
      }
      series.push_back(std::move(s));
    }
  } catch (const std::exception& e) {
    return Fail(absl::InvalidArgumentError(absl::StrCat(series_path, ": ", e.what())));
  }
  if (absl::Status st = clients::WriteLinePlot(out, title, xlabel, series); !st.ok()) return Fail(st);
  Print({{"written", out}, {"series", series.size()}});
  return 0;
}

int RunBleu(const std::string& hyp_path, const std::string& ref_path) {
  auto hyps = ReadSentences(hyp_path);
  if (!hyps.ok()) return Fail(hyps.status());
  auto refs = ReadSentences(ref_path);
  if (!refs.ok()) return Fail(refs.status());
  if (hyps->size() != refs->size()) {
    return Fail(absl::InvalidArgumentError(absl::StrCat(hyp_path, " has ", hyps->size(), " lines but ", ref_path,
                                                        " has ", refs->size(), "; they must pair line by line")));
  }
  std::vector<std::vector<std::vector<std::string>>> ref_sets;
  for (auto& r : *refs) ref_sets.push_back({std::move(r)});
  sim::BleuResult b = sim::CorpusBleu(*hyps, ref_sets);
  Print({{"bleu", b.bleu}, {"precisions", b.precisions}, {"brevity_penalty", b.brevity_penalty}, {"ratio", b.ratio},
         {"hypothesis_length", b.hypothesis_length}, {"reference_length", b.reference_length},
         {"sentences", hyps->size()}});
  return 0;
}

int RunWorldGenerate(const sim::GenerateOptions& options, const std::string& out) {
  absl::StatusOr<sim::GeneratedWorld> world = sim::GenerateWorld(options);
  if (!world.ok()) return Fail(world.status());
  if (absl::Status st = sim::WriteGeneratedWorld(*world, out); !st.ok()) return Fail(st);
  json splits = json::object();
  for (const auto& [split, text] : world->episode_files) splits[split] = json::parse(text).size();
  Print({{"written", out}, {"houses", world->houses.size()}, {"seed", options.seed}, {"games", splits}});
  return 0;
}

// The human NDH val_seen instances split by game for the speaker: games whose game_idx is a multiple of
// `every` are held out (to measure BLEU against people), the rest train. Writes out/ndh/val_seen_{train,heldout}.json.
absl::StatusOr<json> SplitNdhByGame(const std::filesystem::path& source, const std::filesystem::path& out, int every) {
  const std::string path = source.string();
  absl::StatusOr<std::string> text = sim::json::ReadFile(path);
  if (!text.ok()) return text.status();
  json doc = json::parse(*text, nullptr, false);
  if (!doc.is_array()) return absl::InvalidArgumentError(absl::StrCat(path, ": expected a JSON list of NDH instances"));
  json train = json::array(), heldout = json::array();
  std::set<int64_t> train_games, heldout_games;
  for (size_t i = 0; i < doc.size(); ++i) {
    const json& g = doc[i];
    if (!g.is_object() || !g.contains("game_idx") || !g["game_idx"].is_number_integer()) {
      return absl::InvalidArgumentError(absl::StrCat(path, ": instance ", i, ": game_idx: expected an integer"));
    }
    const int64_t game = g["game_idx"].get<int64_t>();
    const bool held = game % every == 0;
    (held ? heldout : train).push_back(g);
    (held ? heldout_games : train_games).insert(game);
  }
  std::error_code ec;
  std::filesystem::create_directories(out / "ndh", ec);
  if (ec) return absl::PermissionDeniedError(absl::StrCat((out / "ndh").string(), ": cannot create: ", ec.message()));
  for (const auto& [name, part] : {std::pair<const char*, const json*>{"val_seen_train.json", &train},
                                   std::pair<const char*, const json*>{"val_seen_heldout.json", &heldout}}) {
    if (absl::Status st = sim::WriteFileAtomically((out / "ndh" / name).string(), part->dump()); !st.ok()) return st;
  }
  return json{{"train", {{"games", train_games.size()}, {"instances", train.size()}}},
              {"heldout", {{"games", heldout_games.size()}, {"instances", heldout.size()}, {"game_idx", heldout_games}}},
              {"held_out_every", every}};
}

// `world script`: scripted games on a data root's own set-ups (the real CVDN ones), written as a data
// root of its own that refers to the source's graphs and annotations by symbolic links.
int RunWorldScript(const std::string& data, const std::string& out, const sim::ScriptOptions& options,
                   int ndh_held_out_every) {
  if (ndh_held_out_every < 1) {
    return Fail(absl::InvalidArgumentError(absl::StrCat("--ndh-held-out-every ", ndh_held_out_every, ": expected >= 1")));
  }
  namespace fs = std::filesystem;
  std::error_code ec;
  const fs::path root = fs::weakly_canonical(fs::absolute(data, ec), ec);
  for (const char* needed : {"matterport/connectivity", "matterport/splits.json", "cvdn/house_target_tuple.json",
                             "cvdn/house_region_to_panorama.json", "cvdn/house_obj_regions.json"}) {
    if (!fs::exists(root / needed, ec)) {
      return Fail(absl::NotFoundError(absl::StrCat((root / needed).string(), ": missing (world script reads the set-ups, ",
                                                   "rooms, objects and house splits of --data)")));
    }
  }
  absl::StatusOr<std::shared_ptr<const sim::World>> world = sim::LoadWorld(
      {.connectivity_dir = (root / "matterport/connectivity").string(), .annotations_dir = (root / "cvdn").string()});
  if (!world.ok()) return Fail(world.status());
  const std::string splits_path = (root / "matterport/splits.json").string();
  absl::StatusOr<std::string> splits_text = sim::json::ReadFile(splits_path);
  if (!splits_text.ok()) return Fail(splits_text.status());
  json splits = json::parse(*splits_text, nullptr, false);
  if (!splits.is_object()) return Fail(absl::InvalidArgumentError(absl::StrCat(splits_path, ": expected {split: [scan, ...]}")));
  std::map<std::string, std::string> split_of;
  for (const auto& [split, scans] : splits.items()) {
    if (!scans.is_array()) return Fail(absl::InvalidArgumentError(absl::StrCat(splits_path, ": ", split, ": expected a list")));
    for (const json& scan : scans) {
      if (scan.is_string()) split_of[scan.get<std::string>()] = split;
    }
  }
  absl::StatusOr<sim::ScriptedGames> games = sim::ScriptGames(**world, split_of, options);
  if (!games.ok()) return Fail(games.status());
  for (const std::string& why : games->dropped) std::cerr << "navchat world script: dropped " << why << "\n";
  fs::create_directories(fs::path(out) / "matterport", ec);
  fs::create_directories(fs::path(out) / "cvdn", ec);
  if (ec) return Fail(absl::PermissionDeniedError(absl::StrCat(out, ": cannot create: ", ec.message())));
  // The graphs and annotations are linked, never copied.
  for (const char* link : {"matterport/connectivity", "matterport/splits.json", "cvdn/house_target_tuple.json",
                           "cvdn/house_region_to_panorama.json", "cvdn/house_obj_regions.json"}) {
    const fs::path at = fs::path(out) / link;
    fs::remove(at, ec);
    fs::create_symlink(root / link, at, ec);
    if (ec) return Fail(absl::PermissionDeniedError(absl::StrCat(at.string(), ": cannot link: ", ec.message())));
  }
  for (const auto& [split, text] : games->split_files) {
    if (absl::Status st = sim::WriteFileAtomically((fs::path(out) / "cvdn" / (split + ".json")).string(), text); !st.ok()) {
      return Fail(st);
    }
  }
  json ndh = nullptr;  // a source without human dialogue has nothing to split
  if (fs::exists(root / "ndh/val_seen.json", ec)) {
    absl::StatusOr<json> split = SplitNdhByGame(root / "ndh/val_seen.json", out, ndh_held_out_every);
    if (!split.ok()) return Fail(split.status());
    ndh = *std::move(split);
  }
  Print({{"written", out}, {"games", games->games}, {"setups", games->setups}, {"dropped", games->dropped.size()},
         {"seed", options.seed}, {"games_per_setup", options.games_per_setup},
         {"val_seen_fraction", options.val_seen_fraction}, {"ndh_val_seen", ndh}});
  return 0;
}

// Dialogue statistics of CVDN/NDH files: games, turns per game, words per turn, vocabulary size.
int RunDialogueStats(const std::vector<std::string>& files) {
  for (const std::string& path : files) {
    absl::StatusOr<std::string> text = sim::json::ReadFile(path);
    if (!text.ok()) return Fail(text.status());
    json doc = json::parse(*text, nullptr, false);
    if (!doc.is_array()) return Fail(absl::InvalidArgumentError(absl::StrCat(path, ": expected a JSON list of games")));
    std::set<std::string> vocabulary;
    int64_t games = 0, turns = 0, words = 0;
    for (const json& g : doc) {
      if (!g.is_object() || !g.contains("dialog_history")) continue;
      ++games;
      for (const json& t : g["dialog_history"]) {
        ++turns;
        for (const std::string& w : sim::SplitSentence(t.value("message", ""))) {
          ++words;
          vocabulary.insert(w);
        }
      }
    }
    Print({{"file", path}, {"games", games}, {"turns_per_game", games ? static_cast<double>(turns) / games : 0.0},
           {"words_per_turn", turns ? static_cast<double>(words) / turns : 0.0}, {"vocabulary", vocabulary.size()}});
  }
  return 0;
}

int RunWorldStats(const DataFlags& data) {
  absl::StatusOr<std::shared_ptr<const sim::World>> world = data.Load();
  if (!world.ok()) return Fail(world.status());
  std::cout << sim::WorldStatsJson(sim::ComputeWorldStats(**world)) << std::endl;
  return 0;
}

absl::StatusOr<std::vector<int>> TrajectoryFromFile(const std::string& path, const sim::Scene& scene,
                                                    const std::string& episode_id) {
  // A results file ([{inst_idx, trajectory: [[viewpoint, heading, elevation], ...]}]) or a JSON list of ids.
  ASSIGN_OR_RETURN(std::string text, sim::json::ReadFile(path));
  json doc = json::parse(text, nullptr, false);
  if (doc.is_discarded()) return absl::InvalidArgumentError(absl::StrCat(path, ": not JSON"));
  json points;
  if (doc.is_array() && !doc.empty() && doc[0].is_string()) {
    points = doc;
  } else if (doc.is_array()) {
    for (const json& item : doc) {
      if (!item.is_object()) continue;
      const json id = item.value("inst_idx", json());
      const std::string id_text = id.is_string() ? id.get<std::string>() : id.dump();
      if (episode_id.empty() || id_text == episode_id) {
        points = item.value("trajectory", json::array());
        break;
      }
    }
  }
  if (!points.is_array() || points.empty()) {
    return absl::InvalidArgumentError(absl::StrCat(path, ": no trajectory", episode_id.empty() ? "" : " for episode ", episode_id));
  }
  std::vector<int> out;
  for (size_t k = 0; k < points.size(); ++k) {
    const json& p = points[k];
    const std::string id = p.is_string() ? p.get<std::string>() : p.is_array() && !p.empty() && p[0].is_string() ? p[0].get<std::string>() : "";
    const std::optional<int> v = scene.Find(id);
    if (!v.has_value()) {
      return absl::InvalidArgumentError(absl::StrCat(path, ": trajectory[", k, "]: unknown viewpoint '", id, "' in ", scene.scan()));
    }
    out.push_back(*v);
  }
  return out;
}

int RunWorldRender(const DataFlags& data, const std::string& scan, const std::string& episodes_path,
                   const std::string& episode_id, const std::string& trajectory, int floor, bool every_floor,
                   const std::string& out) {
  if (every_floor && floor >= 0) return Fail(absl::InvalidArgumentError("--floor and --every-floor: one or the other"));
  absl::StatusOr<std::shared_ptr<const sim::World>> world = data.Load();
  if (!world.ok()) return Fail(world.status());
  const sim::Scene* scene = (*world)->Find(scan);
  if (scene == nullptr) return Fail(absl::NotFoundError(absl::StrCat("--scan ", scan, ": not loaded")));
  clients::MapOptions options;
  options.floor = floor;
  if (!episode_id.empty()) {
    std::string path = episodes_path;
    absl::StatusOr<std::vector<sim::Episode>> eps = LoadEpisodesOrSample(path, data, **world);
    if (!eps.ok()) return Fail(eps.status());
    const sim::Episode* ep = nullptr;
    for (const sim::Episode& e : *eps) {
      if (e.view.id == episode_id) ep = &e;
    }
    if (ep == nullptr) return Fail(absl::NotFoundError(absl::StrCat("--episode ", episode_id, ": not in the episodes")));
    if (ep->view.scan != scan) {
      return Fail(absl::InvalidArgumentError(absl::StrCat("--episode ", episode_id, " is in scan ", ep->view.scan, ", not ", scan)));
    }
    options.start = ep->view.start_viewpoint;
    options.goal_viewpoints = ep->goal.end_viewpoints;
  }
  if (!trajectory.empty()) {
    absl::StatusOr<std::vector<int>> t = TrajectoryFromFile(trajectory, *scene, episode_id);
    if (!t.ok()) return Fail(t.status());
    options.trajectory = *t;
  }
  if (!options.goal_viewpoints.empty()) {
    const int at = options.trajectory.empty() ? options.start : options.trajectory.back();
    options.planner_path = sim::PlannerPath(*scene, at, options.goal_viewpoints);
  }
  absl::StatusOr<std::string> png =
      every_floor ? clients::RenderFloorsPng(*scene, options) : clients::RenderMapPng(*scene, options);
  if (!png.ok()) return Fail(png.status());
  if (absl::Status st = sim::WriteFileAtomically(out, *png); !st.ok()) return Fail(st);
  json line = {{"written", out}, {"scan", scan}, {"bytes", png->size()}};
  if (every_floor) {  // as the maps name them: floor 1 is the lowest
    json floors = json::array();
    for (int f : clients::FloorsOf(*scene, options)) floors.push_back(f + 1);
    line["floors"] = floors;
  }
  Print(line);
  return 0;
}

}  // namespace

int Main(int argc, char** argv) {
  CLI::App app{"navchat: two-agent dialogue navigation (CVDN / RMM). Every command prints JSON lines."};
  app.require_subcommand(1);

  DataFlags scenes_data;
  auto* scenes = app.add_subcommand("scenes", "Counts per scan and in total");
  scenes_data.Add(scenes);

  DataFlags planner_data;
  std::string planner_episodes;
  int hops = sim::kPlannerHops;
  auto* planner = app.add_subcommand("planner", "The guide's planner view at the start of every episode");
  planner_data.Add(planner);
  planner->add_option("--episodes", planner_episodes, "CVDN or NDH episode file");
  planner->add_option("--hops", hops, "hops of the planner view")->capture_default_str();

  DataFlags walk_data;
  std::string walk_scan, walk_viewpoint, walk_actions;
  double walk_heading = 0, walk_elevation = 0;
  auto* walk = app.add_subcommand("walk", "Apply actions from a viewpoint; one line per step");
  walk_data.Add(walk);
  walk->add_option("--scan", walk_scan)->required();
  walk->add_option("--viewpoint", walk_viewpoint)->required();
  walk->add_option("--heading", walk_heading, "radians, 0 = +y, clockwise")->capture_default_str();
  walk->add_option("--elevation", walk_elevation, "radians")->capture_default_str();
  walk->add_option("--actions", walk_actions, "comma-separated: left,right,up,down,forward,stop");

  DataFlags score_data;
  std::string score_episodes, score_results, score_goal, score_task = "game", score_out;
  auto* score = app.add_subcommand("score", "Score a results file; exit 3 when items are invalid or missing");
  score_data.Add(score);
  score->add_option("--episodes", score_episodes, "CVDN or NDH episode file");
  score->add_option("--results", score_results, "RMM/CVDN results JSON")->required();
  score->add_option("--goal", score_goal,
                    "success measured against end_panos|planner_path|player_path|trusted_path (default: end_panos; "
                    "planner_path with --task ndh, tasks/NDH/eval.py's)");
  score->add_option("--task", score_task,
                    "game | ndh: the CVDN leaderboard's NDH figures (dist_to_end_reduction, nav/oracle error, "
                    "success, oracle and oracle path success, SPL, length)")
      ->capture_default_str();
  score->add_option("--out", score_out, "--task ndh: also write them as navchat eval --task ndh's ndh_<condition>.json");

  std::string bleu_hyp, bleu_ref;
  auto* bleu = app.add_subcommand("bleu", "Corpus BLEU-4 (add-one smoothing, CVDN tokenisation)");
  bleu->add_option("--hypotheses", bleu_hyp, "one sentence per line")->required();
  bleu->add_option("--references", bleu_ref, "one sentence per line")->required();

  std::string plot_series, plot_progress, plot_out, plot_title, plot_xlabel = "x";
  auto* plot = app.add_subcommand("plot", "Line charts as PNG: --series FILE ({\"name\": [y...] or {\"x\": [...], "
                                          "\"y\": [...]}}) or an RMM run's --progress (its training curve)");
  plot->add_option("--series", plot_series, "JSON object of named series");
  plot->add_option("--progress", plot_progress, "an RMM run's progress.jsonl");
  plot->add_option("--title", plot_title);
  plot->add_option("--xlabel", plot_xlabel)->capture_default_str();
  plot->add_option("--out", plot_out, "PNG file")->required();

  std::string sample_out;
  auto* sample = app.add_subcommand("sample", "Write the built-in sample world as data files");
  sample->add_option("--out", sample_out)->required();

  app.add_subcommand("train", "Pretrain the navigator or the speaker (runs navchat-train; see navchat train --help)");
  auto* world_cmd = app.add_subcommand("world", "The built-in world: generate houses, their statistics, maps");
  world_cmd->require_subcommand(1);
  sim::GenerateOptions gen;
  std::string gen_out;
  auto* generate = world_cmd->add_subcommand("generate", "Generate houses, games and scripted dialogues as data files");
  generate->add_option("--houses", gen.houses)->capture_default_str();
  generate->add_option("--seed", gen.seed)->capture_default_str();
  generate->add_option("--out", gen_out, "the data root to write (matterport/, cvdn/)")->required();
  std::string script_data, script_out;
  sim::ScriptOptions script;
  auto* script_cmd = world_cmd->add_subcommand(
      "script", "Scripted games on a data root's own set-ups (the real CVDN ones) as a data root of their own");
  script_cmd->add_option("--data", script_data, "the source data root (../shared/data)")->required();
  script_cmd->add_option("--out", script_out, "the data root to write (links to the source's graphs and annotations)")
      ->required();
  script_cmd->add_option("--seed", script.seed)->capture_default_str();
  script_cmd->add_option("--games-per-setup", script.games_per_setup, "dialogue variants per set-up")->capture_default_str();
  script_cmd->add_option("--val-seen-fraction", script.val_seen_fraction,
                         "of the train houses' set-ups held out as val_seen")->capture_default_str();
  script_cmd->add_flag("--arrival-exchange", script.arrival_exchange,
                       "end each game with an exchange in the goal room (the guide says it is there; the navigator stops)");
  int ndh_held_out_every = 5;
  script_cmd->add_option("--ndh-held-out-every", ndh_held_out_every,
                         "human NDH val_seen games whose game_idx is a multiple of this are held out for BLEU "
                         "(ndh/val_seen_heldout.json), the rest train the speaker (ndh/val_seen_train.json)")
      ->capture_default_str();
  std::vector<std::string> dialogue_files;
  auto* dialogue_stats = world_cmd->add_subcommand("dialogue-stats", "Turns per game, words per turn, vocabulary size");
  dialogue_stats->add_option("files", dialogue_files, "CVDN or NDH files")->required();
  DataFlags stats_data;
  auto* stats = world_cmd->add_subcommand("stats", "Statistics of a world's houses (JSON)");
  stats_data.Add(stats);
  stats->add_option("dir", stats_data.data, "a data root (same as --data)");
  DataFlags render_data;
  std::string render_scan, render_episodes, render_episode, render_trajectory, render_out;
  int render_floor = -1;
  auto* render = world_cmd->add_subcommand("render", "A top-down PNG map of a house floor");
  render_data.Add(render);
  render->add_option("--scan", render_scan)->required();
  render->add_option("--episodes", render_episodes, "CVDN or NDH episode file (with --episode)");
  render->add_option("--episode", render_episode, "show this episode's start, goal room and planner path");
  render->add_option("--trajectory", render_trajectory, "a results file or a JSON list of viewpoint ids");
  render->add_option("--floor", render_floor, "default: the start's floor");
  bool render_every_floor = false;
  render->add_flag("--every-floor", render_every_floor,
                   "each floor the start, the trajectory and the goal room are on, the highest first, in one PNG");
  render->add_option("--out", render_out)->required();

  std::function<int()> play_command;
  clients::AddPlayCommands(app, &play_command);
  clients::AddDemoCommand(app, &play_command);
  clients::AddHumanCommands(app, &play_command);
  clients::AddDataCommands(app, &play_command);

  CLI11_PARSE(app, argc, argv);
  if (navchat::rpc::CheckFlagsOnly("navchat")) return 0;
  if (play_command) return play_command();
  if (*generate) return RunWorldGenerate(gen, gen_out);
  if (*script_cmd) return RunWorldScript(script_data, script_out, script, ndh_held_out_every);
  if (*dialogue_stats) return RunDialogueStats(dialogue_files);
  if (*stats) return RunWorldStats(stats_data);
  if (*render) {
    return RunWorldRender(render_data, render_scan, render_episodes, render_episode, render_trajectory, render_floor,
                          render_every_floor, render_out);
  }
  if (*scenes) return RunScenes(scenes_data);
  if (*planner) return RunPlanner(planner_data, planner_episodes, hops);
  if (*walk) return RunWalk(walk_data, walk_scan, walk_viewpoint, walk_heading, walk_elevation, walk_actions);
  if (*score) return RunScore(score_data, score_episodes, score_results, score_goal, score_task, score_out);
  if (*bleu) return RunBleu(bleu_hyp, bleu_ref);
  if (*plot) return RunPlot(plot_series, plot_progress, plot_title, plot_xlabel, plot_out);
  if (*sample) {
    absl::Status st = sim::WriteSampleWorld(sample_out);
    if (!st.ok()) return Fail(st);
    Print({{"written", sample_out}});
    return 0;
  }
  return kExitError;
}

}  // namespace navchat::cli

// `navchat train ...` runs navchat-train (which links LibTorch; the rest of navchat does not): the one
// beside this binary when installed, else the build tree's, else PATH's.
int RunTrain(int argc, char** argv) {
  const std::string path = navchat::clients::FindBinary("navchat-train");
  std::vector<char*> args;
  for (int k = 1; k < argc; ++k) args.push_back(argv[k]);
  args.push_back(nullptr);
  args[0] = const_cast<char*>(path.c_str());
  std::string out;
  for (int k = 2; k + 1 < argc; ++k) {
    if (std::string(argv[k]) == "--out") out = argv[k + 1];
  }
  const bool watch = argc > 2 && std::string(argv[2]) == "rmm" && !out.empty();
  if (!watch) {
    execvp(path.c_str(), args.data());
    std::cerr << "navchat: cannot run navchat-train (looked beside navchat, in the build tree and on PATH)\n";
    return 1;
  }
  // An RMM run: its training curve OUT/curve.png redrawn from OUT/progress.jsonl as it grows.
  const pid_t child = fork();
  if (child == 0) {
    execvp(path.c_str(), args.data());
    std::cerr << "navchat: cannot run navchat-train (looked beside navchat, in the build tree and on PATH)\n";
    _exit(127);
  }
  if (child < 0) return 1;
  const std::string progress = out + "/progress.jsonl";
  std::filesystem::file_time_type drawn{};
  auto redraw = [&] {
    std::error_code ec;
    const auto t = std::filesystem::last_write_time(progress, ec);
    if (ec || t == drawn) return;
    drawn = t;
    (void)navchat::clients::WriteTrainingCurve(progress, out + "/curve.png");
  };
  int status = 0;
  for (int ticks = 1; waitpid(child, &status, WNOHANG) == 0; ++ticks) {
    usleep(100000);
    if (ticks % 50 == 0) redraw();  // every 5 s
  }
  redraw();
  return WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
}

int main(int argc, char** argv) {
  if (argc > 1 && std::string(argv[1]) == "train") return RunTrain(argc, argv);
  return navchat::cli::Main(argc, argv);
}
