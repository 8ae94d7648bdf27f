// Proto <-> domain conversions of the simulator service, in one place: observations, actions, scores.
// Used by the gRPC service and by the engine's in-process simulator, so both answer alike.
#ifndef NAVCHAT_SERVER_CONVERT_H_
#define NAVCHAT_SERVER_CONVERT_H_

#include <string>

#include "absl/status/statusor.h"
#include "navchat/v1/simulator.pb.h"
#include "simulator/metrics.h"
#include "server/simulator_core.h"
#include "simulator/nav_state.h"

namespace navchat::server {

// `state` as the Observation of session `session_id`.
void ToProto(const std::string& session_id, const sim::NavState& state, v1::Observation* out);
v1::Observation ToProto(const std::string& session_id, const sim::NavState& state);
void ToProto(const sim::ItemScore& score, v1::Score* out);
// The planner view of session `session_id`: each node's id and the view there.
void ToProto(const std::string& session_id, const PlannerResult& planner, v1::PlannerViewResponse* out);
// InvalidArgument for ACTION_UNSPECIFIED or a value that is not an action.
absl::StatusOr<sim::Action> FromProto(v1::Action action);
v1::Action ToProto(sim::Action action);

}  // namespace navchat::server

#endif  // NAVCHAT_SERVER_CONVERT_H_
