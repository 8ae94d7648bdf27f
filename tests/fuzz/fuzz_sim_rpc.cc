// libFuzzer: the simulator's request handling, as navchat-sim does it after gRPC has decoded the bytes:
// the input is a sequence of calls, each one byte choosing the RPC, one the caller's role, two the
// length, then that many bytes decoded as the RPC's request message and handed to the core (with the
// service's own checks: states verified by the signer, actions converted). Session ids that are empty or
// one byte long name one of the sessions made so far, so calls reach live sessions, forks and runs.
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "absl/time/clock.h"
#include "navchat/v1/simulator.pb.h"
#include "server/convert.h"
#include "server/session_token.h"
#include "server/simulator_core.h"
#include "simulator/episode.h"
#include "simulator/sample_world.h"

namespace {

using navchat::server::Principal;
using navchat::server::Role;
namespace v1 = navchat::v1;

struct Harness {
  std::unique_ptr<navchat::server::SimulatorCore> core;
  navchat::server::TokenSigner signer = navchat::server::TokenSigner::FromKey(std::string(32, 'k')).value();
  std::vector<std::string> sessions, runs, states;
};

Harness* Make() {
  auto* h = new Harness;
  auto world = navchat::sim::LoadWorldFromFiles(navchat::sim::SampleWorldFiles().world).value();
  auto eps = navchat::sim::ParseEpisodes(navchat::sim::SampleWorldFiles().episodes_json, "sample", *world).value();
  navchat::server::CoreOptions o;
  o.hidden_splits = {"test"};
  o.max_sessions = 2000;
  o.max_sessions_per_principal = 1000;
  o.max_runs_per_principal = 1000;
  h->core = std::make_unique<navchat::server::SimulatorCore>(
      world, std::vector<navchat::server::SplitEpisodes>{{"sample", eps}, {"test", eps}}, o);
  const navchat::server::TokenSigner* signer = &h->signer;
  h->core->EnableStates([signer](const navchat::server::RunInfo& r) { return signer->SignRun(r, r.id); },
                        [signer](const std::string& id) { return signer->VerifyRun(id); });
  return h;
}

Principal Who(uint8_t b) {
  static const Role roles[] = {Role::kNavigator, Role::kGuide, Role::kEvaluator, Role::kAdmin};
  Principal p{(b & 0x10) ? "nav2" : "nav1", roles[b % 4], (b & 0x20) != 0, (b & 0x40) != 0};
  p.keeps_states = (b & 0x80) != 0;
  if (p.role == Role::kGuide) p.name = (b & 0x10) ? "guide1" : "house-guide";
  if (p.role == Role::kEvaluator) p.name = "eval";
  return p;
}

const std::string& Pick(const std::vector<std::string>& pool, const std::string& id) {
  if (id.size() > 1 || pool.empty()) return id;
  return pool[(id.empty() ? 0 : static_cast<uint8_t>(id[0])) % pool.size()];
}

void Keep(Harness& h, const absl::StatusOr<navchat::server::SessionView>& v) {
  if (!v.ok()) return;
  if (h.sessions.size() < 64) h.sessions.push_back(v->id);
  if (v->snapshot.has_value() && h.states.size() < 64) {
    h.states.push_back(h.signer.Sign(*v->snapshot, absl::Now(), absl::Now() + absl::Hours(1)));
  }
}

// The service's AdoptState: verify, check it is the session's, adopt.
void Adopt(Harness& h, const std::string& id, const std::string& state) {
  if (state.empty()) return;
  const std::string& s = state.size() == 1 && !h.states.empty() ? h.states[static_cast<uint8_t>(state[0]) % h.states.size()] : state;
  auto snap = h.signer.Verify(s, absl::Now());
  if (snap.ok() && snap->id == id) (void)h.core->Adopt(*snap);
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  static Harness* h = Make();
  size_t at = 0;
  for (int calls = 0; calls < 32 && at + 4 <= size; ++calls) {
    const uint8_t rpc = data[at], role = data[at + 1];
    const size_t len = std::min<size_t>(size - at - 4, static_cast<size_t>(data[at + 2]) << 8 | data[at + 3]);
    const std::string bytes(reinterpret_cast<const char*>(data + at + 4), len);
    at += 4 + len;
    const Principal who = Who(role);
    switch (rpc % 11) {
      case 0: {
        v1::StartSessionRequest r;
        if (!r.ParseFromString(bytes)) break;
        const std::string& run = r.run_id().size() == 1 && !h->runs.empty() ? Pick(h->runs, r.run_id()) : r.run_id();
        Keep(*h, h->core->Start(who, r.episode_id().empty() ? "0" : r.episode_id(), r.guide(), run));
        break;
      }
      case 1: {
        v1::ObserveRequest r;
        if (!r.ParseFromString(bytes)) break;
        const std::string id = Pick(h->sessions, r.session_id());
        Adopt(*h, id, r.state());
        Keep(*h, h->core->Observe(who, id));
        break;
      }
      case 2: {
        v1::ActRequest r;
        if (!r.ParseFromString(bytes)) break;
        const std::string id = Pick(h->sessions, r.session_id());
        auto action = navchat::server::FromProto(r.action());
        if (!action.ok()) break;
        Adopt(*h, id, r.state());
        Keep(*h, h->core->Act(who, id, *action));
        break;
      }
      case 3: {
        v1::ForkRequest r;
        if (!r.ParseFromString(bytes)) break;
        const std::string id = Pick(h->sessions, r.session_id());
        auto forks = h->core->Fork(who, id, r.count());
        if (forks.ok()) {
          for (const auto& v : *forks) Keep(*h, v);
        }
        break;
      }
      case 4: {
        v1::CloseRequest r;
        if (!r.ParseFromString(bytes)) break;
        std::vector<std::string> ids;
        for (const std::string& id : r.session_ids()) ids.push_back(Pick(h->sessions, id));
        (void)h->core->Close(who, ids, (role & 1) != 0);
        break;
      }
      case 5: {
        v1::PlannerViewRequest r;
        if (!r.ParseFromString(bytes)) break;
        const std::string id = Pick(h->sessions, r.session_id());
        Adopt(*h, id, r.state());
        (void)h->core->Planner(who, id, r.hops());
        break;
      }
      case 6: {
        v1::ScoreRequest r;
        if (!r.ParseFromString(bytes)) break;
        const std::string id = Pick(h->sessions, r.session_id());
        Adopt(*h, id, r.state());
        (void)h->core->Score(who, id);
        break;
      }
      case 7: {
        v1::CreateRunRequest r;
        if (!r.ParseFromString(bytes)) break;
        auto run = h->core->CreateRun(who, r.split().empty() ? "test" : r.split(), r.max_actions());
        if (run.ok() && h->runs.size() < 16) h->runs.push_back(run->id);
        break;
      }
      case 8: {
        v1::ExportSessionRequest r;
        if (!r.ParseFromString(bytes)) break;
        auto snap = h->core->Export(who, Pick(h->sessions, r.session_id()), r.close());
        if (snap.ok() && h->states.size() < 64) h->states.push_back(h->signer.Sign(*snap, absl::Now(), absl::Now() + absl::Hours(1)));
        break;
      }
      case 9: {
        v1::ResumeSessionRequest r;
        if (!r.ParseFromString(bytes)) break;
        const std::string& token = r.token().size() <= 1 && !h->states.empty() ? Pick(h->states, r.token()) : r.token();
        auto snap = h->signer.Verify(token, absl::Now());
        if (snap.ok()) Keep(*h, h->core->Resume(who, *snap));
        break;
      }
      case 10: {
        v1::ListEpisodesRequest r;
        if (!r.ParseFromString(bytes)) break;
        (void)h->core->ListEpisodes(r.split(), r.page_token().size() % 7, r.page_size());
        break;
      }
    }
  }
  // Bounded: the harness keeps what it made small.
  if (h->core->num_sessions() > 1500) {
    (void)h->core->Close(Principal{"root", Role::kAdmin}, h->sessions, true);
    h->sessions.clear();
  }
  return 0;
}
