// Proto <-> domain conversions of the Navigator and Guide services (agents.proto), in one place: the
// engine's gRPC adapters and the agent servers both use them.
#ifndef NAVCHAT_ENGINE_CONVERT_H_
#define NAVCHAT_ENGINE_CONVERT_H_

#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "engine/ports.h"
#include "navchat/v1/agents.pb.h"
#include "server/convert.h"
#include "simulator/nav_state.h"
#include "simulator/world.h"

namespace navchat::engine {

// Observations, actions and scores: the simulator service's conversions (server/convert.h).
using server::FromProto;
using server::ToProto;

// "navigator" / "guide".
std::string SpeakerName(Speaker speaker);
// InvalidArgument naming `field` for anything else.
absl::StatusOr<Speaker> ParseSpeaker(absl::string_view name, absl::string_view field);

// Dialogue turns; ParseTurns: InvalidArgument naming the turn ("dialogue[i].speaker") whose speaker
// is unknown.
void AddTurns(const std::vector<Turn>& turns, google::protobuf::RepeatedPtrField<v1::DialogTurn>* out);
absl::StatusOr<std::vector<Turn>> ParseTurns(const google::protobuf::RepeatedPtrField<v1::DialogTurn>& turns);

v1::AskRequest ToProto(const AskRequest& request);
AskRequest FromProto(const v1::AskRequest& request);
v1::AnswerRequest ToProto(const AnswerRequest& request);
// InvalidArgument naming the dialogue turn whose speaker is unknown.
absl::StatusOr<AnswerRequest> FromProto(const v1::AnswerRequest& request);
v1::RolloutRequest ToProto(const RolloutRequest& request);
// InvalidArgument naming the dialogue turn whose speaker is unknown.
absl::StatusOr<RolloutRequest> FromProto(const v1::RolloutRequest& request);
v1::RolloutResponse ToProto(const RolloutResult& result);
RolloutResult FromProto(const v1::RolloutResponse& response);

// The NavState an observation describes, in `world`; FailedPrecondition when the scan or viewpoint
// is not in it.
absl::StatusOr<sim::NavState> StateOf(const sim::World& world, const v1::Observation& observation);

// What a guide answers from: the navigator's state, observed through `caller` (so the caller must be
// able to see the session), and the planner view's path read through `guide_view` (the guide's
// credential) as viewpoint indices, the navigator's first; empty when no goal is reachable. Errors
// name which of the two reads failed.
struct GuideSituation {
  sim::NavState state;
  std::vector<int> path;
};
absl::StatusOr<GuideSituation> ObserveForGuide(const sim::World& world, SimulatorPort& caller, SimulatorPort& guide_view,
                                               const std::string& session);

void ToProto(const std::vector<Utterance>& utterances, google::protobuf::RepeatedPtrField<v1::Utterance>* out);
std::vector<Utterance> FromProto(const google::protobuf::RepeatedPtrField<v1::Utterance>& utterances);

}  // namespace navchat::engine

#endif  // NAVCHAT_ENGINE_CONVERT_H_
