// The agent servers: Navigator (ask, roll out) and Guide (answer) over the registry's agents. Each
// handler checks the request, converts it (engine/convert.h), makes one call into agents/rollout.h
// over gRPC simulator ports, and converts back. They keep no per-game state: the navigator's recurrent
// state goes back to the caller as a blob. The navigator reaches the simulator with its caller's
// credential; the guide reads the planner view with its own, after checking that its caller may
// observe the session.
#ifndef NAVCHAT_AGENTS_SERVICE_AGENT_SERVICE_H_
#define NAVCHAT_AGENTS_SERVICE_AGENT_SERVICE_H_

#include <memory>
#include <string>

#include "agents/registry.h"
#include "engine/grpc_ports.h"
#include "rpc/auth.h"
#include "grpcpp/grpcpp.h"
#include "navchat/v1/agents.grpc.pb.h"
#include "simulator/world.h"

namespace navchat::agents::service {

// Bounds on what one call may ask for; over them is INVALID_ARGUMENT (or RESOURCE_EXHAUSTED for sizes).
struct AgentLimits {
  int max_actions = 80;        // per Rollout
  int max_rollouts = 64;       // per RolloutBatch (an RMM step at N=3 has 27)
  int max_utterances = 16;     // n per Ask
  int max_answers = 3;         // n per Answer (each answer is a reading of the hidden planner view)
  int max_turns = 64;          // dialogue turns per Rollout
  int max_text_bytes = 2000;   // per question, turn and target
  absl::Duration sim_deadline = absl::Seconds(20);
};

class NavigatorService final : public v1::Navigator::Service {
 public:
  struct Options {
    std::string policy;        // registry spec, for Describe
    std::string questioner;    // registry spec, for Describe
    // The teacher needs the goal: it follows the planner view read with this credential (a guide the
    // session names, or an admin). Empty: the teacher is refused.
    std::string oracle_token;
    AgentLimits limits;
    // Set: callers must hold one of these credentials, a navigator's (or admin) for Ask and Rollout
    // (Describe is public); unset: the simulator alone checks them. Shared, not copied.
    std::shared_ptr<const rpc::Authenticator> callers;
  };
  NavigatorService(std::shared_ptr<const sim::World> world, std::unique_ptr<NavigatorAgent> navigator,
                   std::unique_ptr<SpeakerAgent> questioner, std::shared_ptr<grpc::Channel> simulator, Options options);

  grpc::Status Describe(grpc::ServerContext*, const v1::DescribeRequest*, v1::AgentInfo*) override;
  grpc::Status Ask(grpc::ServerContext*, const v1::AskRequest*, v1::AskResponse*) override;
  grpc::Status Rollout(grpc::ServerContext*, const v1::RolloutRequest*, v1::RolloutResponse*) override;
  grpc::Status RolloutBatch(grpc::ServerContext*, const v1::RolloutBatchRequest*, v1::RolloutBatchResponse*) override;

 private:
  std::shared_ptr<const sim::World> world_;
  std::unique_ptr<NavigatorAgent> navigator_;  // cloned per call
  std::unique_ptr<SpeakerAgent> questioner_;
  std::shared_ptr<grpc::Channel> simulator_;
  Options options_;
  v1::AgentInfo info_;  // Describe's answer, made once
};

class GuideService final : public v1::Guide::Service {
 public:
  struct Options {
    std::string policy;
    std::string token;  // the guide's own simulator credential
    AgentLimits limits;
    std::shared_ptr<const rpc::Authenticator> callers;  // set: Answer needs a navigator (or admin) caller
  };
  GuideService(std::shared_ptr<const sim::World> world, std::unique_ptr<SpeakerAgent> guide,
               std::shared_ptr<grpc::Channel> simulator, Options options);

  grpc::Status Describe(grpc::ServerContext*, const v1::DescribeRequest*, v1::AgentInfo*) override;
  grpc::Status Answer(grpc::ServerContext*, const v1::AnswerRequest*, v1::AnswerResponse*) override;

 private:
  std::shared_ptr<const sim::World> world_;
  std::unique_ptr<SpeakerAgent> guide_;
  std::shared_ptr<grpc::Channel> simulator_;
  Options options_;
  v1::AgentInfo info_;
};

}  // namespace navchat::agents::service

#endif  // NAVCHAT_AGENTS_SERVICE_AGENT_SERVICE_H_
