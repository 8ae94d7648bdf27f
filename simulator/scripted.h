// Rule-based dialogue agents: a guide that describes the planner path in English and a questioner
// that asks about what it sees. Their phrasing varies with a seed but is a pure function of the
// seed and the situation (no hidden state), so games replay exactly. Grammar: docs/world.md.
#ifndef NAVCHAT_SIMULATOR_SCRIPTED_H_
#define NAVCHAT_SIMULATOR_SCRIPTED_H_

#include <cstdint>
#include <span>
#include <string>

#include "absl/strings/string_view.h"
#include "simulator/scene.h"

namespace navchat::sim {

// How a room is called in speech: its type, or "room" when unknown.
std::string RoomWords(const Scene& scene, int viewpoint);
// How an object category is said: "chest of drawers" for chestofdrawer; unknown names as they are.
std::string ObjectWords(absl::string_view category);

class ScriptedGuide {
 public:
  explicit ScriptedGuide(uint64_t seed = 1) : seed_(seed) {}
  // The answer at `viewpoint`, facing `heading` (radians), given the planner path from there (its first
  // node the viewpoint itself; at most 6 nodes), the target and the goal room's viewpoints.
  std::string Answer(const Scene& scene, int viewpoint, double heading, std::span<const int> path,
                     absl::string_view target, std::span<const int> end_viewpoints,
                     absl::string_view question) const;

 private:
  uint64_t seed_;
};

class ScriptedQuestioner {
 public:
  explicit ScriptedQuestioner(uint64_t seed = 1) : seed_(seed) {}
  // A question at `viewpoint` facing `view_index`, about `target`; `turn` counts earlier questions.
  std::string Ask(const Scene& scene, int viewpoint, int view_index, absl::string_view target, int turn) const;

 private:
  uint64_t seed_;
};

}  // namespace navchat::sim

#endif  // NAVCHAT_SIMULATOR_SCRIPTED_H_
