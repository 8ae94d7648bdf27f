// navchat_soak: load and soak against a running navchat-sim, loopback only. `--sessions` sessions played
// by `--threads` client threads (SimClient: states kept, as the engine does) for `--seconds`: each call
// an Act (mostly), an Observe, or now and then a Fork of two that are closed at once; a session that
// reaches 80 actions or stops is closed and a new one started. Prints one JSON object: calls, errors (and
// the first few), calls/s, latency p50/p99, and the server's resident memory (VmRSS of --sim-pid) at the
// start, the middle and the end. Exits 1 when any call failed.
#include <algorithm>
#include <atomic>
#include <chrono>
#include <fstream>
#include <iostream>
#include <mutex>
#include <random>
#include <string>
#include <thread>
#include <vector>

#include "CLI/CLI.hpp"
#include "absl/strings/str_cat.h"
#include "nlohmann/json.hpp"
#include "rpc/channel.h"
#include "sim_client/sim_client.h"

namespace {

using Clock = std::chrono::steady_clock;

long RssKb(int pid) {
  std::ifstream in(absl::StrCat("/proc/", pid, "/status"));
  std::string key;
  long value = -1;
  while (in >> key) {
    if (key == "VmRSS:") {
      in >> value;
      return value;
    }
    std::getline(in, key);
  }
  return value;
}

struct Shared {
  std::mutex mu;
  std::vector<double> latencies_us;
  std::vector<std::string> errors;
  uint64_t calls = 0, failed = 0;
};

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"navchat_soak: sessions against a navchat-sim for a bounded time (loopback)"};
  std::string sim = "127.0.0.1:50051", token, episode;
  int sessions = 1000, threads = 64, seconds = 600, pid = 0;
  app.add_option("--sim", sim, "the simulator (loopback)")->capture_default_str();
  app.add_option("--token", token, "a navigator credential")->required();
  app.add_option("--episode", episode, "the episode every session plays (default: the first listed)");
  app.add_option("--sessions", sessions)->capture_default_str();
  app.add_option("--threads", threads)->capture_default_str();
  app.add_option("--seconds", seconds)->capture_default_str();
  app.add_option("--sim-pid", pid, "the server's process, for its resident memory");
  CLI11_PARSE(app, argc, argv);
  if (sim.rfind("127.", 0) != 0 && sim.rfind("localhost", 0) != 0 && sim.rfind("[::1]", 0) != 0) {
    std::cerr << "navchat_soak: --sim " << sim << ": loopback addresses only\n";
    return 2;
  }
  absl::StatusOr<std::shared_ptr<grpc::Channel>> channel = navchat::rpc::MakeChannel(sim);
  if (!channel.ok()) {
    std::cerr << "navchat_soak: " << channel.status().message() << "\n";
    return 2;
  }
  navchat::sim_client::SimClient probe(*channel, token, absl::Seconds(30));
  if (episode.empty()) {
    auto listed = probe.ListEpisodes("");
    if (!listed.ok() || listed->episodes_size() == 0) {
      std::cerr << "navchat_soak: ListEpisodes: " << (listed.ok() ? "none" : listed.status().message()) << "\n";
      return 2;
    }
    episode = listed->episodes(0).episode_id();
  }

  Shared shared;
  const auto start = Clock::now(), end = start + std::chrono::seconds(seconds);
  std::vector<long> rss = {pid > 0 ? RssKb(pid) : -1};
  std::atomic<bool> stop{false};
  std::thread sampler([&] {
    auto middle = start + std::chrono::seconds(seconds) / 2;
    while (!stop.load() && Clock::now() < middle) std::this_thread::sleep_for(std::chrono::milliseconds(50));
    if (!stop.load()) rss.push_back(pid > 0 ? RssKb(pid) : -1);
  });
  auto worker = [&](int t) {
    navchat::sim_client::SimClient client(*channel, token, absl::Seconds(30));
    std::mt19937_64 rng(static_cast<uint64_t>(t) + 1);
    std::vector<std::string> mine;
    std::vector<int> actions;
    std::vector<bool> can_forward;  // something navigable in view, from the last observation
    std::vector<double> lat;
    std::vector<std::string> errs;
    uint64_t calls = 0, failed = 0;
    auto timed = [&](auto&& call) {
      const auto t0 = Clock::now();
      absl::Status st = call();
      lat.push_back(std::chrono::duration<double, std::micro>(Clock::now() - t0).count());
      ++calls;
      if (!st.ok()) {
        ++failed;
        if (errs.size() < 3) errs.push_back(std::string(st.message()));
      }
      return st;
    };
    auto fresh = [&](size_t k) {
      std::string id;
      bool forward = false;
      (void)timed([&] {
        auto o = client.Start(episode);
        if (o.ok()) id = o->session_id(), forward = o->navigable_size() > 0;
        return o.status();
      });
      if (k < mine.size()) {
        mine[k] = id;
        actions[k] = 0;
        can_forward[k] = forward;
      } else {
        mine.push_back(id);
        actions.push_back(0);
        can_forward.push_back(forward);
      }
    };
    const int share = sessions / threads + (t < sessions % threads ? 1 : 0);
    for (int k = 0; k < share; ++k) fresh(static_cast<size_t>(k));
    while (Clock::now() < end && !mine.empty()) {
      const size_t k = rng() % mine.size();
      if (mine[k].empty()) {
        fresh(k);
        continue;
      }
      const int roll = static_cast<int>(rng() % 100);
      if (roll < 85) {
        const navchat::v1::Action a = roll < 40 && can_forward[k] ? navchat::v1::ACTION_FORWARD
                                      : roll < 62                  ? navchat::v1::ACTION_LEFT
                                                                   : navchat::v1::ACTION_RIGHT;
        bool stopped = false;
        absl::Status st = timed([&] {
          auto o = client.Act(mine[k], a);
          if (o.ok()) stopped = o->stopped(), can_forward[k] = o->navigable_size() > 0;
          return o.status();
        });
        if (st.ok() && (++actions[k] >= 80 || stopped)) {
          (void)timed([&] { return client.Close({mine[k]}).status(); });
          fresh(k);
        }
      } else if (roll < 97) {
        (void)timed([&] { return client.Observe(mine[k]).status(); });
      } else {
        (void)timed([&] {
          auto forks = client.Fork(mine[k], 2);
          if (!forks.ok()) return forks.status();
          std::vector<std::string> ids;
          for (const auto& o : *forks) ids.push_back(o.session_id());
          return client.Close(ids).status();
        });
      }
    }
    for (const std::string& id : mine) {
      if (!id.empty()) (void)client.Close({id});
    }
    std::lock_guard<std::mutex> lock(shared.mu);
    shared.latencies_us.insert(shared.latencies_us.end(), lat.begin(), lat.end());
    shared.calls += calls;
    shared.failed += failed;
    for (std::string& e : errs) {
      if (shared.errors.size() < 5) shared.errors.push_back(std::move(e));
    }
  };
  std::vector<std::thread> pool;
  for (int t = 0; t < threads; ++t) pool.emplace_back(worker, t);
  for (std::thread& t : pool) t.join();
  stop = true;
  sampler.join();
  if (rss.size() < 2) rss.push_back(-1);
  rss.push_back(pid > 0 ? RssKb(pid) : -1);
  const double elapsed = std::chrono::duration<double>(Clock::now() - start).count();
  std::vector<double>& l = shared.latencies_us;
  std::sort(l.begin(), l.end());
  auto pct = [&](double p) { return l.empty() ? 0.0 : l[std::min(l.size() - 1, static_cast<size_t>(p * l.size()))]; };
  nlohmann::json out = {{"sessions", sessions},
                        {"threads", threads},
                        {"seconds", elapsed},
                        {"calls", shared.calls},
                        {"errors", shared.failed},
                        {"first_errors", shared.errors},
                        {"calls_per_s", shared.calls / elapsed},
                        {"latency_p50_us", pct(0.50)},
                        {"latency_p99_us", pct(0.99)},
                        {"rss_kb", {{"start", rss[0]}, {"middle", rss[1]}, {"end", rss[2]}}}};
  std::cout << out.dump() << std::endl;
  return shared.failed == 0 ? 0 : 1;
}
