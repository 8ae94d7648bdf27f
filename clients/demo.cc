#include "clients/demo.h"

#include <sys/wait.h>
#include <unistd.h>

#include <filesystem>
#include <iostream>
#include <memory>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/strings/str_cat.h"
#include "clients/launcher.h"
#include "nlohmann/json.hpp"

namespace navchat::clients {
namespace {

using nlohmann::json;

int Fail(const absl::Status& status) {
  std::cerr << "navchat: " << status.message() << '\n';
  return 1;
}

// Runs a navchat binary to completion, its output shown; its exit code.
int RunChild(const std::string& binary, std::vector<std::string> args) {
  args.insert(args.begin(), binary);
  std::vector<char*> argv;
  for (std::string& a : args) argv.push_back(a.data());
  argv.push_back(nullptr);
  const pid_t pid = fork();
  if (pid == 0) {
    execv(binary.c_str(), argv.data());
    _exit(127);
  }
  int status = 0;
  waitpid(pid, &status, 0);
  return WIFEXITED(status) ? WEXITSTATUS(status) : 1;
}

struct DemoFlags {
  std::string dir = "navchat-demo";
  int train_iterations = 300, limit = 20;
  std::string navigator, guide = "scripted";
  void Add(CLI::App* cmd) {
    cmd->add_option("--dir", dir, "world, checkpoint, logs and results go here")->capture_default_str();
    cmd->add_option("--navigator", navigator, "a navigator spec; default: learned, trained here first if needed");
    cmd->add_option("--train-iterations", train_iterations, "of that first training")->capture_default_str();
    cmd->add_option("--guide", guide, "scripted | learned:CKPT")->capture_default_str();
    cmd->add_option("--limit", limit, "the first N episodes of val_unseen; 0: all")->capture_default_str();
  }
};

int RunDemo(const DemoFlags& f) {
  namespace fs = std::filesystem;
  const std::string world = f.dir + "/world";
  if (!fs::exists(world + "/cvdn/val_unseen.json")) {
    std::cerr << "navchat demo: generating the built-in world in " << world << "\n";
    if (RunChild(FindBinary("navchat"), {"world", "generate", "--out", world}) != 0) return 1;
  }
  std::string navigator = f.navigator;
  if (navigator.empty()) {
    const std::string ckpt = f.dir + "/nav";
    if (!fs::exists(ckpt + "/manifest.json")) {
      std::cerr << "navchat demo: training a navigator for " << f.train_iterations << " iterations into " << ckpt << "\n";
      if (RunChild(FindBinary("navchat-train"), {"navigator", "--data", world, "--iterations", std::to_string(f.train_iterations),
                                                  "--log-every", "50", "--out", ckpt}) != 0) {
        return 1;
      }
    }
    navigator = "learned:" + ckpt;
  }
  StackOptions options;
  options.data = world;
  options.navigator_policy = navigator;
  options.guide_policy = f.guide;
  options.log_dir = f.dir + "/logs";
  options.hidden_splits = {"val_unseen", "test"};
  absl::StatusOr<std::unique_ptr<Stack>> stack = Stack::Launch(options);
  if (!stack.ok()) return Fail(stack.status());
  int rc = 0;
  for (int n : {1, 3}) {
    // N=1 under the three conditions of Table 2; N=3 (27 branches a question) under QA_{1:i-1}.
    rc = std::max(rc, RunChild(FindBinary("navchat"),
                               {"eval", "--coordinator", (*stack)->coordinator().address(), "--token-file", (*stack)->tokens_file(),
                                "--branches", std::to_string(n), "--split", "val_unseen", "--history",
                                n == 1 ? "target,last-qa,all" : "all", "--out", absl::StrCat(f.dir, "/eval-N", n), "--resume",
                                "--limit", std::to_string(f.limit), "--parallel", "2", "--references",
                                world + "/cvdn/val_unseen.json"}));
  }
  (*stack)->Stop();
  return rc;
}

}  // namespace

void AddDemoCommand(CLI::App& app, std::function<int()>* run) {
  auto demo = std::make_shared<DemoFlags>();
  auto* demo_cmd = app.add_subcommand("demo", "The built-in world end to end: generate, train, launch, evaluate (N=1, N=3)");
  demo->Add(demo_cmd);
  demo_cmd->callback([demo, run] { *run = [demo] { return RunDemo(*demo); }; });
}

}  // namespace navchat::clients
