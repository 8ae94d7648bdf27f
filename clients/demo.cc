#include "clients/demo.h"

#include <fcntl.h>
#include <sys/prctl.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <csignal>
#include <chrono>
#include <filesystem>
#include <fstream>
#include <functional>
#include <iostream>
#include <memory>
#include <optional>
#include <set>
#include <sstream>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_join.h"
#include "clients/launcher.h"
#include "nlohmann/json.hpp"
#include "simulator/json_util.h"
#include "simulator/metrics.h"
#include "simulator/world.h"

namespace navchat::clients {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

int Fail(const absl::Status& status) {
  std::cerr << "navchat demo: " << status.message() << '\n';
  return 1;
}

// Runs a navchat binary to completion, its stderr shown; its stdout to `stdout_file` when given, else to
// stderr (the story alone goes to stdout). Its exit code.
int RunChild(const std::string& binary, std::vector<std::string> args, const std::string& stdout_file = "") {
  args.insert(args.begin(), binary);
  std::vector<char*> argv;
  for (std::string& a : args) argv.push_back(a.data());
  argv.push_back(nullptr);
  const pid_t parent = getpid();
  const pid_t pid = fork();
  if (pid < 0) return 1;
  if (pid == 0) {
    // Killed with the demo (the stack it talks to goes with it).
    if (prctl(PR_SET_PDEATHSIG, SIGTERM) < 0 || getppid() != parent) _exit(125);
    if (stdout_file.empty()) {
      if (dup2(STDERR_FILENO, STDOUT_FILENO) < 0) _exit(126);
    } else {
      const int fd = open(stdout_file.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
      if (fd < 0 || dup2(fd, STDOUT_FILENO) < 0) _exit(126);
      close(fd);
    }
    execv(binary.c_str(), argv.data());
    _exit(127);
  }
  int status = 0;
  while (waitpid(pid, &status, 0) < 0) {
    if (errno != EINTR) return 1;
  }
  return WIFEXITED(status) ? WEXITSTATUS(status) : 1;
}

absl::Status Child(const std::string& what, const std::string& binary, std::vector<std::string> args,
                   const std::string& stdout_file = "") {
  const int rc = RunChild(FindBinary(binary), std::move(args), stdout_file);
  if (rc == 0) return absl::OkStatus();
  return absl::InternalError(absl::StrCat(what, ": ", binary, " exited with ", rc,
                                          stdout_file.empty() ? "" : absl::StrCat(" (its output: ", stdout_file, ")")));
}

// The navigator's training budget, chosen on held-out games of the generated world's training houses
// (bench/demo_knee.sh, docs/demo.md): at hidden size 256, 800 iterations made 48-58 % of the ceiling there
// (three seeds), 400 made 22 % and 1200 38-46 %; the reference's 512 made 28 % after 400, in more time.
// With the target cue, 800 made 42-54 % and its stops land (success 30-38 % against 28-35 %).
constexpr int kTrainIterations = 800;
constexpr int kTrainHidden = 256;
constexpr double kTrainLr = 5e-4;

struct DemoFlags {
  std::string dir = "navchat-demo", data;
  int train_iterations = kTrainIterations, limit = 0, hidden = kTrainHidden;
  bool target_cue = true;
  double lr = kTrainLr;
  std::string navigator, guide = "scripted", rule = "confidence";
  void Add(CLI::App* cmd) {
    cmd->add_option("--dir", dir, "world, checkpoint, logs, results and the story go here; a rerun goes on from them")
        ->capture_default_str();
    cmd->add_option("--data", data,
                    "the real data root (matterport/, cvdn/: `navchat data fetch`): scripted games on its set-ups, "
                    "trained in its train houses, evaluated in its val_unseen houses; default: the generated world");
    cmd->add_option("--navigator", navigator, "a navigator spec; default: learned, trained here first");
    cmd->add_option("--train-iterations", train_iterations, "of that training (batches of 10 exchanges)")->capture_default_str();
    cmd->add_option("--lr", lr, "of that training")->capture_default_str();
    cmd->add_option("--hidden", hidden, "the navigator's hidden size (navchat train navigator --hidden)")->capture_default_str();
    cmd->add_flag("--target-cue,!--no-target-cue", target_cue,
                  "the navigator reads whether the target is in its room (navchat train navigator --target-cue)")
        ->capture_default_str();
    cmd->add_option("--guide", guide, "scripted | learned:CKPT")->capture_default_str();
    cmd->add_option("--rule", rule, "how N=3 picks a branch (navchat eval --rule)")->capture_default_str();
    cmd->add_option("--limit", limit,
                    "about N episodes of val_unseen, every (all / N)-th of the split so that they span its houses; 0: all")
        ->capture_default_str();
  }
};

// A rerun goes on from DIR/nav: the same navigator, or a clear refusal (a folder from an earlier demo).
absl::Status SameRecipe(const DemoFlags& f, const std::string& ckpt) {
  absl::StatusOr<std::string> text = sim::json::ReadFile(ckpt + "/manifest.json");
  if (!text.ok()) return absl::OkStatus();  // nothing trained yet
  const nlohmann::json m = nlohmann::json::parse(*text, nullptr, false);
  if (m.is_discarded() || !m.contains("sizes")) return absl::OkStatus();  // navchat-train names what is wrong
  const int64_t hidden = m["sizes"].value("hidden", int64_t{0});
  const bool cue = m["sizes"].value("target_cue", false);
  if (hidden == f.hidden && cue == f.target_cue) return absl::OkStatus();
  return absl::FailedPreconditionError(absl::StrFormat(
      "%s: a navigator of hidden size %d, %s the target cue, from an earlier demo; this one trains hidden size %d, %s "
      "it: run again with --dir NEW (or --hidden %d%s to go on with it)",
      ckpt, hidden, cue ? "with" : "without", f.hidden, f.target_cue ? "with" : "without", hidden,
      cue ? " --target-cue" : " --no-target-cue"));
}

// Wall time of each phase, in order.
class Clock {
 public:
  absl::Status Run(const std::string& phase, const std::function<absl::Status()>& body) {
    const auto t0 = std::chrono::steady_clock::now();
    absl::Status st = body();
    phases_.push_back({phase, std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count()});
    return st;
  }
  std::string Line() const {
    std::vector<std::string> parts;
    double total = 0;
    for (const auto& [name, s] : phases_) {
      parts.push_back(absl::StrCat(name, " ", Seconds(s)));
      total += s;
    }
    return absl::StrCat(absl::StrJoin(parts, " · "), " · total ", Seconds(total));
  }
  json Json() const {
    json j = json::object();
    for (const auto& [name, s] : phases_) j[name] = s;
    return j;
  }
  static std::string Seconds(double s) {
    if (s < 60) return absl::StrFormat("%.0f s", s);
    return absl::StrFormat("%d min %02d s", static_cast<int>(s) / 60, static_cast<int>(s) % 60);
  }

 private:
  std::vector<std::pair<std::string, double>> phases_;
};

// One line of the table: a navigator under one condition, read back from an eval folder.
struct Row {
  std::string label;
  int games = 0;
  double gp = 0, ceiling = 0, success = 0, spl = 0, stopped = 0, actions = 0, bleu_q = -1, bleu_a = -1;
  std::string best_episode;  // the game to draw: a success if any, the largest GP among them
  std::pair<bool, double> best = {false, -1e9};
};

// The condition `history` of the eval in `dir`: summary.json's figures, the ceiling from games.jsonl's scores.
absl::StatusOr<Row> ReadRow(const std::string& dir, const std::string& history, const std::string& label) {
  absl::StatusOr<std::string> text = sim::json::ReadFile(dir + "/summary.json");
  if (!text.ok()) return text.status();
  json summary = json::parse(*text, nullptr, false);
  if (!summary.is_object()) return absl::DataLossError(absl::StrCat(dir, "/summary.json: not a JSON object"));
  auto number = [](const json& c, const char* key, double none) {
    return c.contains(key) && c[key].is_number() ? c[key].get<double>() : none;
  };
  Row row;
  row.label = label;
  bool found = false;
  for (const json& c : summary.value("conditions", json::array())) {
    if (c.value("history", "") != history) continue;
    found = true;
    row.games = static_cast<int>(number(c, "scored", 0));
    row.gp = number(c, "goal_progress", 0);
    row.success = number(c, "success_rate", 0);
    row.spl = number(c, "spl", 0);
    row.stopped = number(c, "stop_rate", 0);
    row.actions = number(c, "mean_actions", 0);
    row.bleu_q = number(c, "bleu_questions", -1);
    row.bleu_a = number(c, "bleu_answers", -1);
  }
  if (!found) return absl::NotFoundError(absl::StrCat(dir, "/summary.json: no condition ", history));
  std::ifstream in(dir + "/games.jsonl");
  std::string line;
  double ceiling = 0;
  int scored = 0;
  std::set<std::string> seen;  // each game once, as the summary counts them
  while (std::getline(in, line)) {
    json j = json::parse(line, nullptr, false);
    if (!j.is_object() || !j.value("ok", false) || j.value("history", "") != history || !j.contains("record")) continue;
    const json score = j["record"].is_object() ? j["record"].value("score", json::object()) : json::object();
    if (!score.is_object() || !score.contains("ceiling") || !score["ceiling"].is_number()) continue;
    if (!seen.insert(j.value("episode_id", "")).second) continue;
    ceiling += score.value("ceiling", 0.0);
    ++scored;
    const std::pair<bool, double> key = {score.value("success", false), score.value("goal_progress", 0.0)};
    if (key > row.best) row.best = key, row.best_episode = j.value("episode_id", "");
  }
  if (scored == 0) return absl::NotFoundError(absl::StrCat(dir, "/games.jsonl: no scored game of ", history));
  if (scored != row.games) {
    return absl::DataLossError(absl::StrFormat("%s: summary.json scores %d games of %s, games.jsonl %d", dir, row.games, history, scored));
  }
  row.ceiling = ceiling / scored;
  return row;
}

std::string Percent(double fraction) { return absl::StrFormat("%.0f %%", 100 * fraction); }

std::string FormatRow(const Row& r) {
  return absl::StrFormat("  %-34s %6.2f  %8s  %7s  %5s  %7s  %7.1f\n", r.label, r.gp,
                         r.ceiling > 0 ? Percent(r.gp / r.ceiling) : "-", Percent(r.success), Percent(r.spl),
                         Percent(r.stopped), r.actions);
}

// The world's splits, as folders of the data root: `eval_root` holds val_unseen (the table), `train_root`
// the training games.
struct Worlds {
  std::string eval_root, train_root, description;
  bool real = false;
};

absl::StatusOr<Worlds> MakeWorlds(const DemoFlags& f) {
  Worlds w;
  if (f.data.empty()) {
    w.eval_root = f.dir + "/world";
    w.train_root = f.dir + "/world3";
    w.description = "the generated world (40 houses, seed 1)";
    if (!fs::exists(w.eval_root + "/cvdn/val_unseen.json")) {
      std::cerr << "navchat demo: generating the built-in world in " << w.eval_root << "\n";
      if (absl::Status st = Child("world", "navchat", {"world", "generate", "--out", w.eval_root}, w.eval_root + ".json");
          !st.ok()) {
        return st;
      }
    }
    // Three scripted dialogues a training set-up (the questions fall at other hops): more to learn from.
    if (!fs::exists(w.train_root + "/cvdn/train.json")) {
      if (absl::Status st = Child("world", "navchat",
                                  {"world", "script", "--data", w.eval_root, "--out", w.train_root, "--games-per-setup", "3"},
                                  w.train_root + ".json");
          !st.ok()) {
        return st;
      }
    }
    return w;
  }
  w.real = true;
  w.eval_root = f.dir + "/real";
  w.train_root = f.dir + "/real3";
  w.description = absl::StrCat("the real houses of ", f.data, " (scripted games on the CVDN set-ups)");
  if (!fs::exists(f.data + "/matterport/connectivity") || !fs::exists(f.data + "/cvdn")) {
    return absl::NotFoundError(absl::StrCat("--data ", f.data,
                                            ": no matterport/connectivity or cvdn folder (fetch them: navchat data fetch --out ", f.data,
                                            ")"));
  }
  for (const auto& [root, variants] : {std::pair{w.eval_root, 1}, std::pair{w.train_root, 3}}) {
    if (fs::exists(root + "/cvdn/val_unseen.json")) continue;
    std::cerr << "navchat demo: scripted games on the real set-ups in " << root << "\n";
    if (absl::Status st = Child("world", "navchat",
                                {"world", "script", "--data", f.data, "--out", root, "--seed", "1", "--games-per-setup",
                                 std::to_string(variants), "--arrival-exchange"},
                                root + ".json");
        !st.ok()) {
      return st;
    }
  }
  return w;
}

// A split file's episodes as the story needs them, read once: each one's id and house.
struct SplitFile {
  std::vector<std::string> ids, scans;
  int size() const { return static_cast<int>(ids.size()); }
};
SplitFile ReadSplit(const std::string& file) {
  SplitFile out;
  absl::StatusOr<std::string> text = sim::json::ReadFile(file);
  if (!text.ok()) return out;
  const json j = json::parse(*text, nullptr, false);
  for (const json& e : j.is_array() ? j : json::array()) {
    out.ids.push_back(e.contains("idx") ? (e["idx"].is_string() ? e["idx"].get<std::string>() : e["idx"].dump()) : "");
    out.scans.push_back(e.value("scan", ""));
  }
  return out;
}

// Every stride-th episode of the split is played (navchat eval --shard 0/stride): about `limit` of them,
// spread over the split's houses (its games come house by house).
int Stride(int all_games, int limit) { return limit > 0 && all_games > limit ? all_games / limit : 1; }

// The episodes played and their houses: every `stride`-th episode of the split from the first.
std::pair<int, int> GamesAndHouses(const SplitFile& split, int stride) {
  std::vector<std::string> scans;
  for (size_t i = 0; i < split.scans.size(); i += stride) scans.push_back(split.scans[i]);
  const int games = static_cast<int>(scans.size());
  std::sort(scans.begin(), scans.end());
  return {games, static_cast<int>(std::unique(scans.begin(), scans.end()) - scans.begin())};
}

// Evaluates `navigator` with the demo's guide on val_unseen in a stack of its own: the conditions
// `histories` at N=`branches`, into `out`; every `stride`-th game.
absl::Status Evaluate(const DemoFlags& f, const Worlds& w, const std::string& navigator, const std::string& logs, int stride,
                      const std::vector<std::pair<int, std::string>>& runs) {
  StackOptions options;
  options.data = w.eval_root;
  options.navigator_policy = navigator;
  options.guide_policy = f.guide;
  options.log_dir = logs;
  options.hidden_splits = {"val_unseen", "test"};
  absl::StatusOr<std::unique_ptr<Stack>> stack = Stack::Launch(options);
  if (!stack.ok()) return stack.status();
  absl::Status result = absl::OkStatus();
  for (const auto& [branches, spec] : runs) {
    const std::string histories = spec.substr(0, spec.find('@'));
    const std::string out = spec.substr(spec.find('@') + 1);
    std::cerr << "navchat demo: " << navigator << ", N=" << branches << ", " << histories << " → " << out << "\n";
    fs::create_directories(out);
    std::vector<std::string> args = {"eval", "--coordinator", (*stack)->coordinator().address(), "--token-file",
                                     (*stack)->tokens_file(), "--branches", std::to_string(branches), "--rule", f.rule,
                                     "--split", "val_unseen", "--history", histories, "--out", out, "--resume",
                                     "--shard", absl::StrCat("0/", stride), "--parallel", "2", "--references",
                                     w.eval_root + "/cvdn/val_unseen.json"};
    result.Update(Child("evaluation", "navchat", args, out + "/table.txt"));
  }
  (*stack)->Stop();
  return result;
}

int RunDemo(const DemoFlags& f) {
  std::error_code ec;
  fs::create_directories(f.dir, ec);
  if (ec) return Fail(absl::InvalidArgumentError(absl::StrCat("--dir ", f.dir, ": ", ec.message())));
  Clock clock;
  Worlds w;
  if (absl::Status st = clock.Run("world", [&] {
        absl::StatusOr<Worlds> made = MakeWorlds(f);
        if (made.ok()) w = *made;
        return made.status();
      });
      !st.ok()) {
    return Fail(st);
  }

  std::string navigator = f.navigator, trained;
  if (navigator.empty()) {
    const std::string ckpt = f.dir + "/nav";
    if (absl::Status st = SameRecipe(f, ckpt); !st.ok()) return Fail(st);
    if (absl::Status st = clock.Run("training", [&] {
          std::cerr << "navchat demo: training a navigator for " << f.train_iterations << " iterations into " << ckpt
                    << " (--resume: a rerun goes on from its last checkpoint)\n";
          std::vector<std::string> args = {"navigator", "--data", w.train_root, "--history", "all", "--examples",
                                           "exchange", "--iterations", std::to_string(f.train_iterations), "--lr",
                                           absl::StrCat(f.lr), "--hidden", std::to_string(f.hidden), "--log-every",
                                           "100", "--out", ckpt, "--resume"};
          if (f.target_cue) args.push_back("--target-cue");
          return Child("training", "navchat-train", args);
        });
        !st.ok()) {
      return Fail(st);
    }
    navigator = "learned:" + ckpt;
    trained = absl::StrFormat("%d iterations, hidden size %d%s, on %d scripted training games", f.train_iterations, f.hidden,
                              f.target_cue ? ", the target cue" : "",
                              ReadSplit(w.train_root + "/cvdn/train.json").size());
  }
  const std::string split_file = w.eval_root + "/cvdn/val_unseen.json";
  const SplitFile split = ReadSplit(split_file);
  const int stride = Stride(split.size(), f.limit);

  const std::string n1 = f.dir + "/eval-N1", n3 = f.dir + "/eval-N3", random = f.dir + "/eval-random";
  if (absl::Status st = clock.Run("evaluation", [&] {
        return Evaluate(f, w, navigator, f.dir + "/logs", stride, {{1, "target,last-qa,all@" + n1}, {3, "all@" + n3}});
      });
      !st.ok()) {
    return Fail(st);
  }
  if (absl::Status st = clock.Run("random baseline", [&] {
        return Evaluate(f, w, "random", f.dir + "/logs-random", stride, {{1, "all@" + random}});
      });
      !st.ok()) {
    return Fail(st);
  }

  std::vector<Row> rows;
  // The rows say which navigator played: "learned", or the rule --navigator named.
  const std::string who =
      absl::StartsWith(navigator, "learned:") ? "learned navigator" : absl::StrCat(navigator, " navigator");
  for (const auto& [dir, history, label] :
       std::vector<std::tuple<std::string, std::string, std::string>>{{n1, "target", who + ", t_O"},
                                                                      {n1, "last-qa", who + ", QA_{i-1}"},
                                                                      {n1, "all", who + ", QA_{1:i-1}"},
                                                                      {n3, "all", who + ", QA_{1:i-1}, N=3"},
                                                                      {random, "all", "random navigator, QA_{1:i-1}"}}) {
    absl::StatusOr<Row> row = ReadRow(dir, history, label);
    if (!row.ok()) return Fail(row.status());
    rows.push_back(*row);
  }
  const Row& main_row = rows[2];
  const Row& rmm_row = rows[3];

  // The map of the learned navigator's best QA_{1:i-1} game: its path, the start and the goal room.
  const std::string map = f.dir + "/map.png";
  std::string scan;
  for (int i = 0; i < split.size(); ++i) {
    if (split.ids[i] == main_row.best_episode) scan = split.scans[i];
  }
  absl::Status map_status = clock.Run("map", [&] {
    if (scan.empty()) return absl::NotFoundError(absl::StrCat("episode ", main_row.best_episode, " not in val_unseen"));
    std::vector<std::string> args = {"world", "render", "--scan", scan, "--episodes", split_file,
                                     "--episode", main_row.best_episode, "--trajectory", n1 + "/results_all.json",
                                     "--every-floor", "--out", map};
    if (w.real) {
      args.insert(args.begin() + 2, {"--data", f.data});
    } else {
      args.insert(args.begin() + 2, {"--data", w.eval_root});
    }
    return Child("map", "navchat", args, f.dir + "/map.json");
  });

  // The story.
  const int all_games = split.size();
  const auto [games, houses] = GamesAndHouses(split, stride);
  std::ostringstream s;
  s << absl::StrFormat("navchat demo on %s: val_unseen, %d of its %d games (one in %d), in %d house%s no navigator was "
                       "trained in\n",
                       w.description, games, all_games, stride, houses, houses == 1 ? "" : "s");
  s << "navigator " << navigator << (trained.empty() ? "" : " (" + trained + ")") << "; guide " << f.guide
    << "; the server keeps val_unseen's goals\n\n";
  s << absl::StrFormat("  %-34s %6s  %8s  %7s  %5s  %7s  %7s\n", "", "GP (m)", "/ceiling", "success", "SPL", "stopped", "actions");
  s << absl::StrFormat("  %-34s %6.2f  %8s  %7s  %5s  %7s  %7s\n", "ceiling: the shortest path", main_row.ceiling, "100 %",
                       "100 %", "100 %", "-", "-");
  for (const Row& r : rows) s << FormatRow(r);
  s << absl::StrFormat("  %-34s (val_unseen is hidden: the teacher needs its goals; it walks the ceiling's path)\n",
                       "teacher navigator");
  s << "\nWhat the figures measure (mean over the games):\n"
       "  GP        goal progress: metres nearer the goal room at the end than at the start\n"
       "  /ceiling  GP as a share of the ceiling: the GP of walking the shortest path to the goal room\n"
       "  success   games that ended within 3 m of the goal room; SPL: success weighted by shortest / walked length\n"
       "  stopped   games the navigator ended itself; the rest ran out of their 80 actions\n"
       "  t_O, QA_{i-1}, QA_{1:i-1}: the navigator reads the target only; the last exchange; the whole dialogue\n"
       "  N=3       RMM inference: at each question 3 questions x 3 answers x 3 action rollouts, the most confident kept\n";
  if (main_row.bleu_q >= 0) {
    s << absl::StrFormat(
        "  BLEU      questions %.1f, answers %.1f (QA_{1:i-1}): the questioner's and guide's words against the split's "
        "scripted dialogues (not human language; 100: word for word)\n",
        100 * main_row.bleu_q, 100 * main_row.bleu_a);
  }
  if (rmm_row.gp < main_row.gp) {
    // Why, from what the rows show: N=3's branch is the navigator's most confident (the server keeps the
    // goals, so nothing else may choose), and a branch that stops sums fewer log-probabilities.
    s << absl::StrFormat("\nN=3 is below N=1 here (%.2f against %.2f m). Each question's branch is the one the navigator is most\n"
                         "confident of (rule %s; the goals stay on the server, so nothing else may choose)",
                         rmm_row.gp, main_row.gp, f.rule);
    if (rmm_row.stopped > main_row.stopped) {
      s << absl::StrFormat(", and it stopped in %s of the\ngames against %s at N=1", Percent(rmm_row.stopped),
                           Percent(main_row.stopped));
      if (f.rule == "confidence") {
        s << ": a branch that stops early sums fewer log-probabilities. --rule horizon-confidence scores a\n"
             "stopped branch over the whole horizon";
      }
    }
    s << " (docs/demo.md).\n";
  }
  s << "\n";
  if (map_status.ok()) {
    s << "Map: " << map << " — game " << main_row.best_episode << " under QA_{1:i-1}"
      << (main_row.best.first ? " (a success)" : "") << ", each floor it touched (the highest on top): green the start, blue the path walked "
      << "(the dot: where it ended), red the goal room's outline, orange the shortest path left from the end\n";
  } else {
    s << "Map: not drawn (" << map_status.message() << ")\n";
  }
  s << "Time: " << clock.Line() << "\n";
  s << "Files: " << n1 << ", " << n3 << ", " << random
    << " (games.jsonl, results_*.json, summary.json, table.txt), story.json\n";
  s << "\nNext (README.md#next):\n"
       "  navchat data fetch --out data && navchat demo --data data --dir demo-real     the same story on the 90 real houses\n"
       "  bench/train_real.sh OUT                                                        the real-house recipe's agents\n"
       "  navchat up --data DIR, then navchat eval --coordinator ADDR ...                 evaluate your own agents\n"
       "  navchat up, then navchat human web --stack navchat-logs                         play as a person in a browser\n";
  std::cout << s.str() << std::flush;

  json story = {{"world", w.description}, {"navigator", navigator}, {"guide", f.guide}, {"games", games},
                {"ceiling", main_row.ceiling}, {"phases_seconds", clock.Json()}, {"map", map_status.ok() ? map : ""}};
  for (const Row& r : rows) {
    story["rows"].push_back({{"label", r.label}, {"games", r.games}, {"goal_progress", r.gp}, {"ceiling", r.ceiling},
                             {"success", r.success}, {"spl", r.spl}, {"stopped", r.stopped}, {"actions", r.actions}});
  }
  if (absl::Status st = sim::WriteFileAtomically(f.dir + "/story.json", story.dump(1) + "\n"); !st.ok()) return Fail(st);
  if (absl::Status st = sim::WriteFileAtomically(f.dir + "/story.txt", s.str()); !st.ok()) return Fail(st);
  return 0;
}

}  // namespace

void AddDemoCommand(CLI::App& app, std::function<int()>* run) {
  auto demo = std::make_shared<DemoFlags>();
  auto* demo_cmd = app.add_subcommand(
      "demo", "End to end on the generated world (or --data: the real houses): make the games, train a navigator, launch the "
              "four processes, evaluate on the unseen houses beside the ceiling and a random navigator, draw a game");
  demo->Add(demo_cmd);
  demo_cmd->callback([demo, run, demo_cmd] {
    // The training flags shape the navigator the demo trains; with --navigator it trains none.
    std::vector<std::string> unused;
    for (const char* name : {"--train-iterations", "--lr", "--hidden", "--target-cue"}) {
      if (!demo->navigator.empty() && demo_cmd->get_option(name)->count() > 0) unused.push_back(name);
    }
    if (!unused.empty()) {
      *run = [unused] {
        return Fail(absl::InvalidArgumentError(absl::StrCat(
            absl::StrJoin(unused, ", "), ": with --navigator the demo trains no navigator (train one with navchat "
                                         "train navigator, or leave --navigator out)")));
      };
      return;
    }
    *run = [demo] { return RunDemo(*demo); };
  });
}

}  // namespace navchat::clients
