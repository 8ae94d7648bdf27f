// The game engine: dialogue games between a navigator and a guide on a simulator (the paper's
// Algorithm 1), with RMM branch rollouts, budgets and records. It talks only to the three ports of
// ports.h, so the coordinator, `navchat eval`, replay, the RMM trainer and human players all play
// through this one loop, over gRPC or in-process.
//
// A game: the first question comes before the first action, then one every `ask_every` actions, at
// most `max_exchanges` of them; at most `max_actions` actions; the navigator may stop. With N > 1 a
// question is an RMM step: N questions (the first greedy, the others sampled at `temperature`), N
// answers to each, and for each of the N*N question-answer pairs `rollouts` action sequences over the
// horizon (the first argmax, the others sampled from the policy, each seeded from the game's seed),
// every one on its own fork of the session, run in parallel on the executor. The rule's best branch
// wins (values within 1e-5 tie, the first wins); the game goes on from it with its question, answer
// and first `ask_every` actions (all of them after the last question), so questions keep their
// spacing.
#ifndef NAVCHAT_ENGINE_GAME_H_
#define NAVCHAT_ENGINE_GAME_H_

#include <atomic>
#include <optional>
#include <string>

#include "absl/status/statusor.h"
#include "absl/synchronization/mutex.h"
#include "engine/executor.h"
#include "engine/ports.h"
#include "navchat/v1/agents.pb.h"

namespace navchat::engine {

struct GamePorts {
  SimulatorPort* simulator = nullptr;  // the sessions' owner: the navigator's credential
  NavigatorPort* navigator = nullptr;
  GuidePort* guide = nullptr;
  std::string guide_name;              // the guide credential's name, which every session names
};

// Port calls made by every game so far, and the time spent waiting on each.
struct Usage {
  std::atomic<int64_t> simulator_calls{0}, navigator_calls{0}, guide_calls{0};
  std::atomic<int64_t> simulator_us{0}, navigator_us{0}, guide_us{0};
  std::atomic<int64_t> ask_calls{0}, ask_us{0};  // the navigator's Ask calls, part of navigator_*
};

class GameEngine {
 public:
  // Ports and executor are not owned and must outlive the engine.
  GameEngine(GamePorts ports, Executor* executor);

  // Plays `episode` (its id and target are read). `scorer` is the simulator port the final Score (and
  // the progress rule's) is asked through: an evaluator's gets the score; with any other (or none) the
  // record carries score_error instead. The error of a failed port call names the port and method.
  // Must not be called from a task of the executor.
  absl::StatusOr<v1::GameRecord> Play(const v1::Episode& episode, const v1::GameOptions& options,
                                      SimulatorPort* scorer) const;
  // Describe of both agents (asked once, then remembered).
  absl::StatusOr<v1::CoordinatorInfo> Describe() const;
  const Usage& usage() const { return usage_; }

 private:
  class Game;
  GamePorts ports_;
  Executor* executor_;
  mutable Usage usage_;
  // The navigator answered RolloutBatch with UNIMPLEMENTED: its rollouts go one by one from then on.
  mutable std::atomic<bool> rollout_batch_unimplemented_{false};
  mutable absl::Mutex info_mu_;
  mutable std::optional<v1::CoordinatorInfo> info_ ABSL_GUARDED_BY(info_mu_);
};

// A seed for one call of a game, from the game's seed and the call's coordinates.
uint64_t MixSeed(uint64_t seed, std::initializer_list<uint64_t> parts);

}  // namespace navchat::engine

#endif  // NAVCHAT_ENGINE_GAME_H_
