#include "engine/local_simulator.h"

#include "server/convert.h"

namespace navchat::engine {
namespace {

absl::StatusOr<v1::Observation> View(const absl::StatusOr<server::SessionView>& v) {
  if (!v.ok()) return v.status();
  return server::ToProto(v->id, v->state);
}

}  // namespace

LocalSimulator::LocalSimulator(std::shared_ptr<server::SimulatorCore> core, server::Principal who)
    : core_(std::move(core)), who_(std::move(who)) {}

absl::StatusOr<v1::Observation> LocalSimulator::Start(const std::string& episode_id, const std::string& guide,
                                                      const std::string& run) {
  return View(core_->Start(who_, episode_id, guide, run));
}

absl::StatusOr<v1::Observation> LocalSimulator::Observe(const std::string& session) {
  return View(core_->Observe(who_, session));
}

absl::StatusOr<v1::Observation> LocalSimulator::Act(const std::string& session, v1::Action action) {
  absl::StatusOr<sim::Action> a = server::FromProto(action);
  if (!a.ok()) return a.status();
  return View(core_->Act(who_, session, *a));
}

absl::StatusOr<std::vector<v1::Observation>> LocalSimulator::Fork(const std::string& session, int count) {
  absl::StatusOr<std::vector<server::SessionView>> copies = core_->Fork(who_, session, count);
  if (!copies.ok()) return copies.status();
  std::vector<v1::Observation> out;
  for (const server::SessionView& v : *copies) out.push_back(server::ToProto(v.id, v.state));
  return out;
}

absl::Status LocalSimulator::Close(const std::vector<std::string>& sessions) {
  return core_->Close(who_, sessions).status();
}

absl::StatusOr<v1::PlannerViewResponse> LocalSimulator::PlannerView(const std::string& session) {
  absl::StatusOr<server::PlannerResult> r = core_->Planner(who_, session, 0);
  if (!r.ok()) return r.status();
  v1::PlannerViewResponse out;
  server::ToProto(session, *r, &out);
  return out;
}

absl::StatusOr<v1::Score> LocalSimulator::Score(const std::string& session) {
  absl::StatusOr<sim::ItemScore> s = core_->Score(who_, session);
  if (!s.ok()) return s.status();
  v1::Score out;
  server::ToProto(*s, &out);
  return out;
}

std::unique_ptr<LocalSimulator> MakeLocalSimulator(std::shared_ptr<const sim::World> world, const std::string& split,
                                                   std::vector<sim::Episode> episodes) {
  auto core = std::make_shared<server::SimulatorCore>(
      std::move(world), std::vector<server::SplitEpisodes>{{split, std::move(episodes)}}, server::CoreOptions{});
  return std::make_unique<LocalSimulator>(std::move(core), server::Principal{"local-admin", server::Role::kAdmin});
}

}  // namespace navchat::engine
