// One navigator's position in a scene, with Matterport3D-simulator action semantics on
// discretised angles. A small trivially copyable value: forking a session is a copy.
// Not thread-safe; the Scene it points to must outlive it.
#ifndef NAVCHAT_SIMULATOR_NAV_STATE_H_
#define NAVCHAT_SIMULATOR_NAV_STATE_H_

#include <optional>
#include <span>
#include "absl/strings/string_view.h"

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "simulator/scene.h"

namespace navchat::sim {

enum class Action : uint8_t { kLeft = 0, kRight, kUp, kDown, kForward, kStop };
inline constexpr int kNumActions = 6;

absl::string_view ActionName(Action action);
// "left", "right", "up", "down", "forward", "stop" (also "<end>"); InvalidArgument otherwise.
absl::StatusOr<Action> ParseAction(absl::string_view name);

class NavState {
 public:
  // InvalidArgument when `viewpoint` is out of range or not included.
  static absl::StatusOr<NavState> Start(const Scene* scene, int viewpoint, double heading_radians,
                                        double elevation_radians = 0.0);
  // A state exactly as saved (session export/resume): InvalidArgument naming the bad field.
  static absl::StatusOr<NavState> Restore(const Scene* scene, int viewpoint, int heading_step, int elevation_level,
                                          int steps, bool stopped);

  // left/right turn 30 degrees; up/down move between -30, 0, +30 degrees and saturate; forward moves
  // to Navigable()[0]; stop ends the episode.
  // FailedPrecondition after stop; InvalidArgument for forward with nothing navigable in view.
  absl::Status Apply(Action action);

  const Scene& scene() const { return *scene_; }
  int viewpoint() const { return viewpoint_; }
  int heading_step() const { return heading_step_; }
  int elevation_level() const { return elevation_level_; }
  int view_index() const { return ViewIndex(heading_step_, elevation_level_); }
  double heading() const { return heading_step_ * kAngleStep; }
  double elevation() const { return (elevation_level_ - 1) * kAngleStep; }
  bool stopped() const { return stopped_; }
  int steps() const { return steps_; }  // actions applied, stop included
  // Viewpoints reachable by forward from the current view, nearest the view centre first.
  std::span<const NavigableEntry> Navigable() const { return scene_->Navigable(viewpoint_, view_index()); }

 private:
  NavState(const Scene* scene, int viewpoint, int heading_step, int elevation_level)
      : scene_(scene), viewpoint_(viewpoint), heading_step_(heading_step), elevation_level_(elevation_level) {}

  const Scene* scene_;
  int viewpoint_;
  int steps_ = 0;
  int8_t heading_step_;
  int8_t elevation_level_;
  bool stopped_ = false;
};

static_assert(std::is_trivially_copyable_v<NavState>);
static_assert(sizeof(NavState) <= 24, "docs/data.md promises a state of at most 24 bytes");

}  // namespace navchat::sim

#endif  // NAVCHAT_SIMULATOR_NAV_STATE_H_
