#include "simulator/nav_state.h"

#include <array>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"

namespace navchat::sim {
namespace {
constexpr std::array<absl::string_view, kNumActions> kActionNames = {"left", "right", "up",
                                                                    "down", "forward", "stop"};
}  // namespace

absl::string_view ActionName(Action action) { return kActionNames[static_cast<int>(action)]; }

absl::StatusOr<Action> ParseAction(absl::string_view name) {
  for (int i = 0; i < kNumActions; ++i) {
    if (kActionNames[i] == name) return static_cast<Action>(i);
  }
  if (name == "<end>") return Action::kStop;
  return absl::InvalidArgumentError(
      absl::StrCat("unknown action '", name, "'; expected left, right, up, down, forward or stop"));
}

absl::StatusOr<NavState> NavState::Start(const Scene* scene, int viewpoint, double heading, double elevation) {
  if (viewpoint < 0 || viewpoint >= scene->num_viewpoints()) {
    return absl::InvalidArgumentError(absl::StrCat("viewpoint index ", viewpoint, " out of range in scan ",
                                                   scene->scan(), " (", scene->num_viewpoints(), " viewpoints)"));
  }
  if (!scene->viewpoint(viewpoint).included) {
    return absl::InvalidArgumentError(absl::StrCat("viewpoint '", scene->viewpoint(viewpoint).id, "' of scan ",
                                                   scene->scan(), " is not included in the navigation graph"));
  }
  return NavState(scene, viewpoint, HeadingStep(heading), ElevationLevel(elevation));
}

absl::StatusOr<NavState> NavState::Restore(const Scene* scene, int viewpoint, int heading_step,
                                           int elevation_level, int steps, bool stopped) {
  absl::StatusOr<NavState> state = Start(scene, viewpoint, 0.0);
  if (!state.ok()) return state.status();
  if (heading_step < 0 || heading_step >= kHeadingSteps) {
    return absl::InvalidArgumentError(absl::StrCat("heading_step ", heading_step, ", expected 0..", kHeadingSteps - 1));
  }
  if (elevation_level < 0 || elevation_level >= kElevationLevels) {
    return absl::InvalidArgumentError(absl::StrCat("elevation_level ", elevation_level, ", expected 0..", kElevationLevels - 1));
  }
  if (steps < 0) return absl::InvalidArgumentError(absl::StrCat("steps ", steps, ", expected >= 0"));
  state->heading_step_ = static_cast<int8_t>(heading_step);
  state->elevation_level_ = static_cast<int8_t>(elevation_level);
  state->steps_ = steps;
  state->stopped_ = stopped;
  return state;
}

absl::Status NavState::Apply(Action action) {
  if (stopped_) {
    return absl::FailedPreconditionError(
        absl::StrCat("episode already stopped; '", ActionName(action), "' not applied"));
  }
  if (static_cast<int>(action) >= kNumActions) {
    return absl::InvalidArgumentError(absl::StrCat("action code ", static_cast<int>(action), " out of range"));
  }
  switch (action) {
    case Action::kLeft:
      heading_step_ = static_cast<int8_t>((heading_step_ + kHeadingSteps - 1) % kHeadingSteps);
      break;
    case Action::kRight:
      heading_step_ = static_cast<int8_t>((heading_step_ + 1) % kHeadingSteps);
      break;
    case Action::kUp:
      if (elevation_level_ < kElevationLevels - 1) ++elevation_level_;
      break;
    case Action::kDown:
      if (elevation_level_ > 0) --elevation_level_;
      break;
    case Action::kForward: {
      auto nav = Navigable();
      if (nav.empty()) {
        return absl::InvalidArgumentError(absl::StrFormat(
            "forward: no navigable viewpoint within 40 degrees of heading %d at viewpoint '%s' of scan %s",
            heading_step_ * 30, scene_->viewpoint(viewpoint_).id, scene_->scan()));
      }
      viewpoint_ = nav[0].viewpoint;
      break;
    }
    case Action::kStop:
      stopped_ = true;
      break;
  }
  ++steps_;
  return absl::OkStatus();
}

}  // namespace navchat::sim
