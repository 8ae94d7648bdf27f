// The simulator port in-process, over the simulator core itself (no gRPC): for the RMM trainer, tests
// and in-process games. Every call acts as one principal (usually an admin: an in-process caller holds
// the data anyway). Thread-safe (the core is).
#ifndef NAVCHAT_ENGINE_LOCAL_SIMULATOR_H_
#define NAVCHAT_ENGINE_LOCAL_SIMULATOR_H_

#include <memory>

#include "engine/ports.h"
#include "server/simulator_core.h"

namespace navchat::engine {

class LocalSimulator final : public SimulatorPort {
 public:
  LocalSimulator(std::shared_ptr<server::SimulatorCore> core, server::Principal who);

  absl::StatusOr<v1::Observation> Start(const std::string& episode_id, const std::string& guide,
                                        const std::string& run) override;
  absl::StatusOr<v1::Observation> Observe(const std::string& session) override;
  absl::StatusOr<v1::Observation> Act(const std::string& session, v1::Action action) override;
  absl::StatusOr<std::vector<v1::Observation>> Fork(const std::string& session, int count) override;
  absl::Status Close(const std::vector<std::string>& sessions) override;
  absl::StatusOr<v1::PlannerViewResponse> PlannerView(const std::string& session) override;
  absl::StatusOr<v1::Score> Score(const std::string& session) override;
  // In process the core holds every session: no signed state travels.
  std::string StateOf(const std::string& session) override { return ""; }
  void Remember(const std::string& session, const std::string& state) override {}

  server::SimulatorCore& core() { return *core_; }

 private:
  std::shared_ptr<server::SimulatorCore> core_;
  server::Principal who_;
};

// An in-process simulator over a core of its own holding `episodes` as split `split`, every call as an
// admin (the RMM trainer's, which holds the data anyway).
std::unique_ptr<LocalSimulator> MakeLocalSimulator(std::shared_ptr<const sim::World> world, const std::string& split,
                                                   std::vector<sim::Episode> episodes);

}  // namespace navchat::engine

#endif  // NAVCHAT_ENGINE_LOCAL_SIMULATOR_H_
