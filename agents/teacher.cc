#include "agents/teacher.h"

#include <algorithm>
#include <array>
#include <limits>

#include "simulator/planner.h"

namespace navchat::agents {

sim::Action TeacherAction(const sim::NavState& state, std::span<const int> goal_viewpoints) {
  return TeacherAction(state, goal_viewpoints, sim::ForwardDistances(state.scene(), goal_viewpoints));
}

sim::Action TeacherAction(const sim::NavState& state, std::span<const int> goal_viewpoints,
                          std::span<const double> dist) {
  const sim::Scene& scene = state.scene();
  const int here = state.viewpoint();
  if (std::find(goal_viewpoints.begin(), goal_viewpoints.end(), here) != goal_viewpoints.end()) {
    return sim::Action::kStop;
  }
  // The neighbour to move to: the one `forward` can reach (first in some view) that starts the
  // shortest walk to the goal room over the graph forward can walk.
  int target = -1;
  double target_cost = std::numeric_limits<double>::infinity();
  for (int view = 0; view < sim::kNumViews; ++view) {
    const std::span<const sim::NavigableEntry> nav = scene.Navigable(here, view);
    if (nav.empty()) continue;
    const double cost = nav[0].distance + dist[nav[0].viewpoint];
    if (cost < target_cost) target_cost = cost, target = nav[0].viewpoint;
  }
  if (target < 0) return sim::Action::kStop;  // the goal cannot be reached from here
  const std::span<const sim::NavigableEntry> nav = state.Navigable();
  if (!nav.empty() && nav[0].viewpoint == target) return sim::Action::kForward;
  // The fewest turns and tilts to a view where the target is first (breadth-first over the 36
  // views); the first action of that sequence.
  const int start_view = state.view_index();
  std::array<int, sim::kNumViews> first_action;
  first_action.fill(-1);
  std::array<int, sim::kNumViews> queue;
  int head = 0, tail = 0;
  queue[tail++] = start_view;
  first_action[start_view] = static_cast<int>(sim::Action::kStop);  // visited
  while (head < tail) {
    const int view = queue[head++];
    const int h = view % sim::kHeadingSteps, e = view / sim::kHeadingSteps;
    const std::pair<sim::Action, int> moves[] = {
        {sim::Action::kLeft, sim::ViewIndex((h + sim::kHeadingSteps - 1) % sim::kHeadingSteps, e)},
        {sim::Action::kRight, sim::ViewIndex((h + 1) % sim::kHeadingSteps, e)},
        {sim::Action::kUp, sim::ViewIndex(h, std::min(e + 1, sim::kElevationLevels - 1))},
        {sim::Action::kDown, sim::ViewIndex(h, std::max(e - 1, 0))}};
    for (const auto& [action, to] : moves) {
      if (first_action[to] >= 0) continue;
      first_action[to] = view == start_view ? static_cast<int>(action) : first_action[view];
      const std::span<const sim::NavigableEntry> there = scene.Navigable(here, to);
      if (!there.empty() && there[0].viewpoint == target) return static_cast<sim::Action>(first_action[to]);
      queue[tail++] = to;
    }
  }
  return sim::Action::kRight;  // unreachable: the target is first in some view
}

}  // namespace navchat::agents
