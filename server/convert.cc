#include "server/convert.h"

#include "absl/strings/str_cat.h"

namespace navchat::server {

void ToProto(const std::string& session_id, const sim::NavState& state, v1::Observation* o) {
  const sim::Scene& scene = state.scene();
  o->set_session_id(session_id);
  o->set_scan(scene.scan());
  o->set_viewpoint(scene.viewpoint(state.viewpoint()).id);
  o->set_heading(state.heading());
  o->set_elevation(state.elevation());
  o->set_view_index(state.view_index());
  o->set_steps(state.steps());
  o->set_stopped(state.stopped());
  for (const sim::NavigableEntry& e : state.Navigable()) {
    v1::NavigableViewpoint* n = o->add_navigable();
    n->set_viewpoint(scene.viewpoint(e.viewpoint).id);
    n->set_rel_heading(e.rel_heading);
    n->set_rel_elevation(e.rel_elevation);
    n->set_distance(e.distance);
  }
}

v1::Observation ToProto(const std::string& session_id, const sim::NavState& state) {
  v1::Observation o;
  ToProto(session_id, state, &o);
  return o;
}

void ToProto(const sim::ItemScore& s, v1::Score* out) {
  out->set_goal_progress(s.goal_progress);
  out->set_oracle_goal_progress(s.oracle_goal_progress);
  out->set_ceiling(s.ceiling);
  out->set_nav_error(s.nav_error);
  out->set_oracle_nav_error(s.oracle_nav_error);
  out->set_success(s.success);
  out->set_oracle_success(s.oracle_success);
  out->set_spl(s.spl);
  out->set_path_length(s.path_length);
  for (double g : s.gp_curve) out->add_gp_curve(g);
  for (double g : s.gp_per_point) out->add_gp_per_point(g);
  for (const sim::PathGoalScore& p : s.path_goals) {
    v1::PathGoalScore* g = out->add_path_goals();
    g->set_goal(sim::GoalKindName(p.goal));
    g->set_nav_error(p.nav_error);
    g->set_oracle_nav_error(p.oracle_nav_error);
    g->set_success(p.success);
    g->set_oracle_success(p.oracle_success);
    g->set_spl(p.spl);
    g->set_shortest_length(p.shortest_length);
  }
}

void ToProto(const std::string& session_id, const PlannerResult& planner, v1::PlannerViewResponse* out) {
  for (size_t k = 0; k < planner.path.size(); ++k) {
    out->add_path(planner.views[k].scene().viewpoint(planner.path[k]).id);
    ToProto(session_id, planner.views[k], out->add_steps());
  }
}

absl::StatusOr<sim::Action> FromProto(v1::Action a) {
  switch (a) {
    case v1::ACTION_LEFT: return sim::Action::kLeft;
    case v1::ACTION_RIGHT: return sim::Action::kRight;
    case v1::ACTION_UP: return sim::Action::kUp;
    case v1::ACTION_DOWN: return sim::Action::kDown;
    case v1::ACTION_FORWARD: return sim::Action::kForward;
    case v1::ACTION_STOP: return sim::Action::kStop;
    default: return absl::InvalidArgumentError(absl::StrCat("action: ", static_cast<int>(a), " is not an action"));
  }
}

v1::Action ToProto(sim::Action a) {
  switch (a) {
    case sim::Action::kLeft: return v1::ACTION_LEFT;
    case sim::Action::kRight: return v1::ACTION_RIGHT;
    case sim::Action::kUp: return v1::ACTION_UP;
    case sim::Action::kDown: return v1::ACTION_DOWN;
    case sim::Action::kForward: return v1::ACTION_FORWARD;
    case sim::Action::kStop: return v1::ACTION_STOP;
  }
  return v1::ACTION_UNSPECIFIED;
}

}  // namespace navchat::server
