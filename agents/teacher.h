// The shortest-path teacher (reference brief §2.6, with navchat's forward semantics): the one action
// that brings a NavState closer to the goal room.
#ifndef NAVCHAT_AGENTS_TEACHER_H_
#define NAVCHAT_AGENTS_TEACHER_H_

#include <span>

#include "simulator/nav_state.h"

namespace navchat::agents {

// stop in a goal viewpoint; else move along the shortest walk to the goal room over the graph that
// `forward` can walk (sim::ForwardDistances): forward when the walk's next node is first in view,
// else the first of the fewest turns and tilts that make it first.
sim::Action TeacherAction(const sim::NavState& state, std::span<const int> goal_viewpoints);
// The same with sim::ForwardDistances(scene, goal_viewpoints) computed once by the caller.
sim::Action TeacherAction(const sim::NavState& state, std::span<const int> goal_viewpoints,
                          std::span<const double> forward_distances);

}  // namespace navchat::agents

#endif  // NAVCHAT_AGENTS_TEACHER_H_
