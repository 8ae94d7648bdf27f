// The simulator server over loopback gRPC, each figure beside a baseline from the same run:
// Act vs an empty RPC on the same server and channel (goal: ratio <= 1.3), ActBatch session-steps per
// second (goal >= 200,000), a Play stream step, Fork. The server runs in this process on the built-in
// sample world; client and server share the machine's cores.
#include <cstdio>
#include <map>
#include <set>

#include "absl/synchronization/mutex.h"
#include "benchmark/benchmark.h"
#include "grpcpp/grpcpp.h"
#include "navchat/bench/echo.grpc.pb.h"
#include "navchat/v1/simulator.grpc.pb.h"
#include "server/simulator_service.h"
#include "simulator/sample_world.h"

namespace navchat {
namespace {

constexpr char kToken[] = "bench-navigator-token";

class EchoService final : public bench::Echo::Service {
  grpc::Status Empty(grpc::ServerContext*, const bench::Empty*, bench::Empty*) override { return grpc::Status::OK; }
};

struct Fixture {
  EchoService echo;
  std::unique_ptr<server::Server> server;
  std::shared_ptr<grpc::Channel> channel;
  std::unique_ptr<v1::Simulator::Stub> sim;
  std::unique_ptr<bench::Echo::Stub> empty;

  Fixture() {
    auto world = sim::LoadWorldFromFiles(sim::SampleWorldFiles().world).value();
    auto episodes = sim::ParseEpisodes(sim::SampleWorldFiles().episodes_json, "sample", *world).value();
    server::CoreOptions core;
    core.max_sessions = core.max_sessions_per_principal = 200000;
    auto c = std::make_unique<server::SimulatorCore>(world, std::vector<server::SplitEpisodes>{{"sample", episodes}},
                                                     core);
    server::Server::Options options;
    options.extra_services = {&echo};
    options.listen.max_message_bytes = 64 << 20;
    server = server::Server::BuildAndStart(options, std::move(c),
                                           server::Authenticator::FromSpecs({std::string("navigator:bench:") + kToken}).value(),
                                           server::TokenSigner::Random())
                 .value();
    grpc::ChannelArguments args;
    args.SetMaxReceiveMessageSize(64 << 20);
    channel = grpc::CreateCustomChannel("127.0.0.1:" + std::to_string(server->port()),
                                        grpc::InsecureChannelCredentials(), args);
    sim = v1::Simulator::NewStub(channel);
    empty = bench::Echo::NewStub(channel);
  }
  void Auth(grpc::ClientContext* c) const { c->AddMetadata("authorization", std::string("Bearer ") + kToken); }
  std::string StartSession() {
    grpc::ClientContext c;
    Auth(&c);
    v1::StartSessionRequest req;
    req.set_episode_id("0");
    v1::StartSessionResponse res;
    if (!sim->StartSession(&c, req, &res).ok()) std::abort();
    return res.observation().session_id();
  }
};

Fixture& F() {
  static Fixture* f = new Fixture();
  return *f;
}

void BM_EmptyRpc(benchmark::State& state) {
  Fixture& f = F();
  bench::Empty req, res;
  for (auto _ : state) {
    grpc::ClientContext c;
    f.Auth(&c);  // the same metadata as Act carries
    if (!f.empty->Empty(&c, req, &res).ok()) state.SkipWithError("Empty failed");
  }
}
BENCHMARK(BM_EmptyRpc)->UseRealTime();

// One action a call on a game-length session (a fresh one every 80 actions, untimed). With
// `keeps_state` the client works as SimClient does: it sends the session's last state back with each
// call and says it keeps states, so the server signs the new one into every response (what lets any
// replica serve the session).
void ActLoop(benchmark::State& state, bool keeps_state) {
  Fixture& f = F();
  v1::ActRequest req;
  v1::ActResponse res;
  bool left = true;
  int taken = 80;
  for (auto _ : state) {
    if (taken == 80) {
      state.PauseTiming();
      req.set_session_id(f.StartSession());
      req.clear_state();
      taken = 0;
      state.ResumeTiming();
    }
    grpc::ClientContext c;
    f.Auth(&c);
    if (keeps_state) c.AddMetadata("navchat-client-held", "1");
    req.set_action(left ? v1::ACTION_LEFT : v1::ACTION_RIGHT);
    left = !left;
    if (!f.sim->Act(&c, req, &res).ok()) state.SkipWithError("Act failed");
    if (keeps_state) req.set_state(res.observation().state());
    ++taken;
  }
}
void BM_Act(benchmark::State& state) { ActLoop(state, false); }
BENCHMARK(BM_Act)->UseRealTime();
void BM_ActKeepingState(benchmark::State& state) { ActLoop(state, true); }
BENCHMARK(BM_ActKeepingState)->UseRealTime();

// One call acting on `sessions` sessions; items = session-steps.
void BM_ActBatch(benchmark::State& state) {
  Fixture& f = F();
  const int n = static_cast<int>(state.range(0));
  v1::ActBatchRequest req;
  for (int k = 0; k < n; ++k) {
    v1::ActRequest* a = req.add_acts();
    a->set_session_id(f.StartSession());
  }
  v1::ActBatchResponse res;
  bool left = true;
  int taken = 0;
  for (auto _ : state) {
    if (++taken == 80) {  // game-length sessions: fresh ones every 80 actions, untimed
      state.PauseTiming();
      for (v1::ActRequest& a : *req.mutable_acts()) a.set_session_id(f.StartSession());
      taken = 0;
      state.ResumeTiming();
    }
    for (v1::ActRequest& a : *req.mutable_acts()) a.set_action(left ? v1::ACTION_LEFT : v1::ACTION_RIGHT);
    left = !left;
    grpc::ClientContext c;
    f.Auth(&c);
    if (!f.sim->ActBatch(&c, req, &res).ok() || res.results(0).code() != 0) state.SkipWithError("ActBatch failed");
  }
  state.SetItemsProcessed(state.iterations() * n);
  state.counters["response_bytes"] = static_cast<double>(res.ByteSizeLong());
}
BENCHMARK(BM_ActBatch)->Arg(100)->Arg(1000)->Arg(4096)->UseRealTime();

void BM_PlayStep(benchmark::State& state) {
  Fixture& f = F();
  const std::string id = f.StartSession();
  grpc::ClientContext c;
  f.Auth(&c);
  auto stream = f.sim->Play(&c);
  v1::PlayRequest req;
  req.set_session_id(id);
  v1::PlayResponse res;
  bool left = true;
  int taken = 0;
  for (auto _ : state) {
    if (++taken == 80) {  // a fresh game-length session every 80 actions, untimed
      state.PauseTiming();
      req.set_session_id(f.StartSession());
      taken = 0;
      state.ResumeTiming();
    }
    req.set_action(left ? v1::ACTION_LEFT : v1::ACTION_RIGHT);
    left = !left;
    if (!stream->Write(req) || !stream->Read(&res) || res.code() != 0) state.SkipWithError("Play step failed");
  }
  stream->WritesDone();
  (void)stream->Finish();
}
BENCHMARK(BM_PlayStep)->UseRealTime();

void BM_Fork(benchmark::State& state) {
  Fixture& f = F();
  v1::ForkRequest req;
  req.set_session_id(f.StartSession());
  req.set_count(static_cast<int>(state.range(0)));
  v1::ForkResponse res;
  v1::CloseRequest close;
  for (auto _ : state) {
    grpc::ClientContext c;
    f.Auth(&c);
    if (!f.sim->Fork(&c, req, &res).ok()) state.SkipWithError("Fork failed");
    for (const v1::Observation& o : res.observations()) close.add_session_ids(o.session_id());
    if (close.session_ids_size() >= 2000) {
      state.PauseTiming();
      grpc::ClientContext cc;
      f.Auth(&cc);
      v1::CloseResponse closed;
      (void)f.sim->Close(&cc, close, &closed);
      close.clear_session_ids();
      state.ResumeTiming();
    }
  }
}
BENCHMARK(BM_Fork)->Arg(1)->Arg(9)->UseRealTime();

// Prints the console table, then the ratios the issue sets goals for.
class RatioReporter : public benchmark::ConsoleReporter {
 public:
  void ReportRuns(const std::vector<Run>& runs) override {
    for (const Run& r : runs) {  // the median when repeated, else the one run
      if (r.run_type == Run::RT_Aggregate && r.aggregate_name == "median") {
        ns_[r.run_name.str()] = r.GetAdjustedRealTime();
        medians_.insert(r.run_name.str());
      } else if (r.run_type == Run::RT_Iteration && !medians_.contains(r.run_name.str())) {
        ns_[r.run_name.str()] = r.GetAdjustedRealTime();
      }
    }
    ConsoleReporter::ReportRuns(runs);
  }
  void Finalize() override {
    ConsoleReporter::Finalize();
    if (ns_.contains("BM_Act/real_time") && ns_.contains("BM_EmptyRpc/real_time")) {
      std::printf("act_vs_empty_rpc_ratio %.3f (goal <= 1.3)\n", ns_["BM_Act/real_time"] / ns_["BM_EmptyRpc/real_time"]);
    }
    if (ns_.contains("BM_ActKeepingState/real_time") && ns_.contains("BM_Act/real_time")) {
      std::printf("act_keeping_state_vs_act_ratio %.3f\n", ns_["BM_ActKeepingState/real_time"] / ns_["BM_Act/real_time"]);
    }
    if (ns_.contains("BM_ActBatch/4096/real_time")) {
      std::printf("actbatch_4096_session_steps_per_s %.0f (goal >= 200000)\n",
                  4096 / (ns_["BM_ActBatch/4096/real_time"] * 1e-9));
    }
    if (ns_.contains("BM_PlayStep/real_time") && ns_.contains("BM_EmptyRpc/real_time")) {
      std::printf("play_step_vs_empty_rpc_ratio %.3f\n", ns_["BM_PlayStep/real_time"] / ns_["BM_EmptyRpc/real_time"]);
    }
  }

 private:
  std::map<std::string, double> ns_;
  std::set<std::string> medians_;
};

}  // namespace
}  // namespace navchat

int main(int argc, char** argv) {
  // As navchat-sim does: Debian's Abseil checks lock order on every Mutex operation otherwise.
  absl::SetMutexDeadlockDetectionMode(absl::OnDeadlockCycle::kIgnore);
  benchmark::Initialize(&argc, argv);
  navchat::RatioReporter reporter;
  benchmark::RunSpecifiedBenchmarks(&reporter);
  benchmark::Shutdown();
  return 0;
}
