#include "clients/launcher.h"

#include <fcntl.h>
#include <poll.h>
#include <signal.h>
#include <sys/prctl.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <random>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"
#include "nlohmann/json.hpp"
#include "simulator/metrics.h"

namespace navchat::clients {

std::string FindBinary(const std::string& name) {
  std::error_code ec;
  const std::filesystem::path self = std::filesystem::read_symlink("/proc/self/exe", ec);
  std::vector<std::string> candidates;
  if (!ec) {
    // In a build tree (CMakeCache.txt one level up) each binary has its folder; a stale copy beside
    // navchat from an older layout must not win. Installed, they all sit beside navchat.
    const std::filesystem::path build = self.parent_path().parent_path();
    const bool build_tree = std::filesystem::exists(build / "CMakeCache.txt", ec);
    std::vector<std::string> tree;
    for (const char* dir : {"server", "agents", "clients"}) tree.push_back((build / dir / name).string());
    if (build_tree) candidates = tree;
    candidates.push_back((self.parent_path() / name).string());
    if (!build_tree) candidates.insert(candidates.end(), tree.begin(), tree.end());
  }
  for (const std::string& c : candidates) {
    if (std::filesystem::exists(c, ec)) return c;
  }
  return name;  // PATH
}

std::string RandomToken() {
  std::random_device rd;
  std::string out;
  static const char* hex = "0123456789abcdef";
  for (int i = 0; i < 32; ++i) {
    const unsigned byte = rd() & 0xff;
    out += hex[byte >> 4];
    out += hex[byte & 15];
  }
  return out;
}

absl::StatusOr<std::unique_ptr<Child>> Child::Spawn(const std::string& name, const std::string& binary,
                                                    const std::vector<std::string>& args, const std::string& log_file,
                                                    absl::Duration timeout) {
  const int log = ::open(log_file.c_str(), O_WRONLY | O_CREAT | O_APPEND, 0644);
  if (log < 0) return absl::PermissionDeniedError(absl::StrCat(log_file, ": cannot open the log"));
  int out[2];
  if (::pipe(out) != 0) {
    ::close(log);
    return absl::InternalError("pipe failed");
  }
  std::vector<std::string> argv_s = {binary};
  argv_s.insert(argv_s.end(), args.begin(), args.end());
  std::vector<char*> argv;
  for (std::string& a : argv_s) argv.push_back(a.data());
  argv.push_back(nullptr);
  const pid_t parent = ::getpid();
  const pid_t pid = ::fork();
  if (pid < 0) return absl::InternalError("fork failed");
  if (pid == 0) {
    ::prctl(PR_SET_PDEATHSIG, SIGTERM);  // never outlive the launcher
    if (::getppid() != parent) ::_exit(1);
    ::setpgid(0, 0);                      // Ctrl-C reaches the launcher, which stops children in order
    sigset_t none;
    sigemptyset(&none);
    ::sigprocmask(SIG_SETMASK, &none, nullptr);
    ::dup2(out[1], 1);
    ::dup2(log, 2);
    ::close(out[0]);
    ::close(out[1]);
    ::close(log);
    ::execv(binary.c_str(), argv.data());
    ::dprintf(2, "cannot run %s\n", binary.c_str());
    ::_exit(127);
  }
  ::close(out[1]);
  ::close(log);
  auto child = std::unique_ptr<Child>(new Child());
  child->name_ = name;
  child->pid_ = pid;
  // The first stdout line says where it listens.
  std::string line;
  const absl::Time deadline = absl::Now() + timeout;
  char c;
  while (line.find('\n') == std::string::npos) {
    pollfd p{out[0], POLLIN, 0};
    const int ms = static_cast<int>(absl::ToInt64Milliseconds(deadline - absl::Now()));
    if (ms <= 0 || ::poll(&p, 1, ms) <= 0) {
      ::close(out[0]);
      return absl::DeadlineExceededError(absl::StrCat(name, " did not start serving within ", absl::FormatDuration(timeout),
                                                      "; see ", log_file));
    }
    if (::read(out[0], &c, 1) != 1) {
      ::close(out[0]);
      int status = 0;
      ::waitpid(pid, &status, 0);
      child->pid_ = -1;
      return absl::FailedPreconditionError(absl::StrCat(name, " exited before serving (status ", status, "); see ", log_file));
    }
    line += c;
  }
  ::close(out[0]);
  nlohmann::json j = nlohmann::json::parse(line, nullptr, false);
  if (j.is_discarded() || !j.contains("listening")) {
    return absl::InternalError(absl::StrCat(name, " printed '", line, "' instead of its address"));
  }
  child->address_ = j["listening"].get<std::string>();
  return child;
}

int Child::Stop(absl::Duration grace) {
  if (pid_ <= 0) return status_;
  ::kill(pid_, SIGTERM);
  const absl::Time deadline = absl::Now() + grace;
  int status = 0;
  while (::waitpid(pid_, &status, WNOHANG) == 0) {
    if (absl::Now() > deadline) {
      ::kill(pid_, SIGKILL);
      ::waitpid(pid_, &status, 0);
      break;
    }
    absl::SleepFor(absl::Milliseconds(20));
  }
  pid_ = -1;
  status_ = WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
  return status_;
}

Child::~Child() { Stop(); }

absl::StatusOr<std::unique_ptr<Stack>> Stack::Launch(const StackOptions& o) {
  auto stack = std::unique_ptr<Stack>(new Stack());
  stack->log_dir_ = o.log_dir;
  std::error_code ec;
  std::filesystem::create_directories(o.log_dir, ec);
  if (ec) return absl::PermissionDeniedError(absl::StrCat(o.log_dir, ": cannot create: ", ec.message()));
  Tokens& t = stack->tokens_;
  t = {RandomToken(), RandomToken(), RandomToken(), RandomToken(), RandomToken()};
  const std::string tokens_json = nlohmann::json{{"navigator", t.navigator}, {"guide", t.guide},
                                                 {"evaluator", t.evaluator}, {"admin", t.admin}}.dump(2);
  if (absl::Status st = sim::WriteFileAtomically(stack->tokens_file(), tokens_json + "\n"); !st.ok()) return st;
  ::chmod(stack->tokens_file().c_str(), 0600);
  // Credentials reach the simulator in a file, never on a command line.
  const std::string creds = o.log_dir + "/credentials.json";
  const nlohmann::json c = {{"credentials",
                             {{{"name", "coordinator"}, {"role", "navigator"}, {"token", t.navigator}},
                              {{"name", "guide"}, {"role", "guide"}, {"token", t.guide}, {"trusted", true}},
                              {{"name", "eval"}, {"role", "evaluator"}, {"token", t.evaluator}},
                              {{"name", "oracle"}, {"role", "guide"}, {"token", t.oracle}, {"oracle", true}},
                              {{"name", "admin"}, {"role", "admin"}, {"token", t.admin}}}}};
  if (absl::Status st = sim::WriteFileAtomically(creds, c.dump(2) + "\n"); !st.ok()) return st;
  ::chmod(creds.c_str(), 0600);
  auto write_token = [&](const std::string& file, const std::string& token) {
    absl::Status st = sim::WriteFileAtomically(file, token + "\n");
    ::chmod(file.c_str(), 0600);
    return st;
  };
  const std::string guide_token = o.log_dir + "/guide.token", nav_token = o.log_dir + "/navigator.token",
                    oracle_token = o.log_dir + "/oracle.token";
  for (absl::Status st : {write_token(guide_token, t.guide), write_token(nav_token, t.navigator), write_token(oracle_token, t.oracle)}) {
    if (!st.ok()) return st;
  }
  const std::string any = absl::StrCat(o.host, ":0");
  std::vector<std::string> data = o.data.empty() ? std::vector<std::string>{} : std::vector<std::string>{"--data", o.data};
  std::vector<std::string> sim_args = {"--address", any, "--credentials", creds};
  sim_args.insert(sim_args.end(), data.begin(), data.end());
  for (const std::string& e : o.episodes) sim_args.insert(sim_args.end(), {"--episodes", e});
  if (!o.hidden_splits.empty()) sim_args.insert(sim_args.end(), {"--hidden-splits", absl::StrJoin(o.hidden_splits, ",")});
  auto spawn = [&](const std::string& name, std::vector<std::string> args) -> absl::Status {
    absl::StatusOr<std::unique_ptr<Child>> child =
        Child::Spawn(name, FindBinary("navchat-" + name), args, absl::StrCat(o.log_dir, "/", name, ".log"), absl::Seconds(120));
    if (!child.ok()) return child.status();
    stack->children_.push_back(*std::move(child));
    return absl::OkStatus();
  };
  if (absl::Status st = spawn("sim", sim_args); !st.ok()) return st;
  const std::string sim = stack->children_[0]->address();
  // Every server checks its callers against the same credentials file.
  std::vector<std::string> nav_args = {"--address", any, "--sim", sim, "--policy", o.navigator_policy,
                                       "--questioner", o.questioner, "--credentials", creds};
  // Least privilege: only the teacher (an oracle baseline) gets a planner-view credential, and that one
  // reads no hidden split; no agent gets the admin credential.
  if (o.navigator_policy == "teacher") nav_args.insert(nav_args.end(), {"--oracle-token-file", oracle_token});
  nav_args.insert(nav_args.end(), data.begin(), data.end());
  if (absl::Status st = spawn("navigator", nav_args); !st.ok()) return st;
  if (o.human_guide.empty()) {
    std::vector<std::string> guide_args = {"--address", any, "--sim", sim, "--policy", o.guide_policy, "--token-file", guide_token,
                                           "--credentials", creds};
    guide_args.insert(guide_args.end(), data.begin(), data.end());
    if (absl::Status st = spawn("guide", guide_args); !st.ok()) return st;
    stack->guide_address_ = stack->children_[2]->address();
  } else {
    stack->guide_address_ = o.human_guide;
  }
  std::vector<std::string> coordinator_args = {"--address", any, "--sim", sim, "--navigator", stack->children_[1]->address(),
                                               "--guide", stack->guide_address_, "--navigator-token-file", nav_token,
                                               "--guide-name", "guide", "--credentials", creds};
  if (!o.human_guide.empty()) coordinator_args.insert(coordinator_args.end(), {"--call-deadline-seconds", "900"});
  if (absl::Status st = spawn("coordinator", coordinator_args); !st.ok()) return st;
  const nlohmann::json addresses = {{"simulator", sim}, {"navigator", stack->children_[1]->address()},
                                    {"guide", stack->guide_address_}, {"coordinator", stack->coordinator().address()},
                                    {"human_guide", !o.human_guide.empty()},
                                    {"data", o.data.empty() ? "" : std::filesystem::absolute(o.data).string()},
                                    {"tokens", std::filesystem::absolute(stack->tokens_file()).string()}};
  if (absl::Status st = sim::WriteFileAtomically(stack->stack_file(), addresses.dump(2) + "\n"); !st.ok()) return st;
  return stack;
}

void Stack::Stop() {
  for (auto it = children_.rbegin(); it != children_.rend(); ++it) (*it)->Stop();
  children_.clear();
}

}  // namespace navchat::clients
