// The three ports the game engine plays through — a simulator, a navigator, a guide — and the data
// that crosses them. gRPC adapters (grpc_ports.h), in-process ones (local_simulator.h here,
// agents/local_agents.h for registry agents) and, later, people implement them. Implementations must
// be thread-safe: a game calls them from several branches at once. They report failures as statuses;
// an exception that escapes one fails that call (Internal), never the engine.
#ifndef NAVCHAT_ENGINE_PORTS_H_
#define NAVCHAT_ENGINE_PORTS_H_

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "navchat/v1/agents.pb.h"
#include "navchat/v1/simulator.pb.h"

namespace navchat::engine {

// Sessions of one caller (the credential the port was made with).
class SimulatorPort {
 public:
  virtual ~SimulatorPort() = default;
  // A new session at the episode's start; `guide` names the guide that may read its planner view.
  // `run`: the evaluation run the session belongs to (empty: none).
  virtual absl::StatusOr<v1::Observation> Start(const std::string& episode_id, const std::string& guide,
                                                const std::string& run) = 0;
  virtual absl::StatusOr<v1::Observation> Observe(const std::string& session) = 0;
  virtual absl::StatusOr<v1::Observation> Act(const std::string& session, v1::Action action) = 0;
  // One action on each of several sessions, in order: each item its observation or its own error (a
  // failed item does not stop the others). The call fails as a whole only when none was tried. The
  // default acts one by one through Act, so a port that wraps another and watches its Act sees them.
  struct SessionAction {
    std::string session;
    v1::Action action = v1::ACTION_UNSPECIFIED;
  };
  virtual absl::StatusOr<std::vector<absl::StatusOr<v1::Observation>>> ActBatch(const std::vector<SessionAction>& acts) {
    std::vector<absl::StatusOr<v1::Observation>> out;
    out.reserve(acts.size());
    for (const SessionAction& a : acts) out.push_back(Act(a.session, a.action));
    return out;
  }
  // `count` independent copies.
  virtual absl::StatusOr<std::vector<v1::Observation>> Fork(const std::string& session, int count) = 0;
  virtual absl::Status Close(const std::vector<std::string>& sessions) = 0;
  // The next hops of the shortest path, current viewpoint first (guides; empty when no goal is
  // reachable).
  virtual absl::StatusOr<v1::PlannerViewResponse> PlannerView(const std::string& session) = 0;
  // The session's metrics (evaluators).
  virtual absl::StatusOr<v1::Score> Score(const std::string& session) = 0;
  // The session's last signed state this port saw (Observation.state; "" when none or in-process), and
  // one seen elsewhere: another port's, or one handed over in a request. With the state a port's calls
  // reach any simulator replica. Pure: a port that wraps another must pass both on (the web page's
  // watcher once dropped them, and an agent navigator restarted from the episode's start each exchange).
  virtual std::string StateOf(const std::string& session) = 0;
  virtual void Remember(const std::string& session, const std::string& state) = 0;
};

enum class Speaker { kNavigator, kGuide };

struct Turn {
  Speaker speaker = Speaker::kNavigator;
  std::string text;
  int nav_idx = 0;  // actions taken before it
};

struct Utterance {
  std::string text;
  double log_prob = 0;  // the sequence's log-probability; 0 for scripted speakers
};

// A navigator or guide port answers ABORTED when its player left (a person quit, or an idle seat
// timed out): the game ends there, recorded with end_reason "abandoned", never as a failed call.

// n utterances: the first greedy, the others sampled at `temperature` from `seed`.
struct AskRequest {
  std::string session;
  std::string target;
  int turn = 0;  // questions asked before this one
  int n = 1;
  double temperature = 0.6;
  uint64_t seed = 1;
  std::string session_state;  // its signed state (SimulatorPort::StateOf), so any replica serves it
};
struct AnswerRequest {
  std::string session;
  std::string target;
  std::string question;
  int n = 1;
  double temperature = 0.6;
  uint64_t seed = 1;
  std::vector<Turn> dialogue;  // the exchanges before this question (a person reads them)
  std::string session_state;  // its signed state (SimulatorPort::StateOf), so any replica serves it
};

struct RolloutRequest {
  std::string session;
  std::string target;
  std::vector<Turn> dialogue;       // the exchanges so far (the condition picks what is read)
  v1::HistoryCondition history = v1::HISTORY_UNSPECIFIED;
  std::string state;                // empty: the episode's first call
  int max_actions = 1;
  bool sample = false;              // sample each action from the policy (no temperature), else argmax
  uint64_t seed = 1;                // of the samples
  int keep_state_after = 0;         // > 0: also return the state after that many actions
  int questions_left = 0;           // questions the game may still ask (a person may ask one now)
  std::string session_state;  // its signed state (SimulatorPort::StateOf), so any replica serves it
  bool next_entropy = false;  // also the policy's entropies (RolloutResult.entropies, .next_entropy)
};
struct RolloutResult {
  std::vector<v1::Action> actions;
  std::vector<double> log_probs;             // of each action under the policy (0 for rules)
  std::vector<v1::Observation> observations; // after each action
  std::string state;                         // hand back on the next call
  std::string kept_state;                    // after keep_state_after actions (when asked and reached)
  bool stopped = false;
  // When asked (RolloutRequest.next_entropy) and the policy has them (nats): each action's
  // distribution's entropy, and that of the action after the last (not when stopped).
  std::vector<double> entropies;
  std::optional<double> next_entropy;
  // The navigator asks now, before more actions (a person chose to): the next question comes next,
  // not after the usual spacing. Only while questions are left.
  bool ask = false;
  // The player left during the rollout (why; in process only, e.g. a person's idle seat): the actions
  // above reached the simulator and are the game's, then the game ends as abandoned. A rollout that fails
  // instead loses its actions from the record while the simulator keeps them.
  std::string abandoned;
};

class NavigatorPort {
 public:
  virtual ~NavigatorPort() = default;
  virtual absl::StatusOr<v1::AgentInfo> Describe() = 0;
  virtual absl::StatusOr<std::vector<Utterance>> Ask(const AskRequest& request) = 0;
  virtual absl::StatusOr<RolloutResult> Rollout(const RolloutRequest& request) = 0;
  // The rollouts of one RMM step at once (the forks of one session; the navigator batches their
  // encodings and decoder steps): results as Rollout's, in order; it fails as a whole, naming the
  // rollout, when one does. Unimplemented (the default: people, rules over gRPC, Python agents): the
  // engine sends each as a Rollout, as before.
  virtual absl::StatusOr<std::vector<RolloutResult>> RolloutBatch(const std::vector<RolloutRequest>& requests) {
    (void)requests;
    return absl::UnimplementedError("this navigator has no RolloutBatch");
  }
};

class GuidePort {
 public:
  virtual ~GuidePort() = default;
  virtual absl::StatusOr<v1::AgentInfo> Describe() = 0;
  virtual absl::StatusOr<std::vector<Utterance>> Answer(const AnswerRequest& request) = 0;
};

}  // namespace navchat::engine

#endif  // NAVCHAT_ENGINE_PORTS_H_
