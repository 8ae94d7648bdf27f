#include "server/simulator_service.h"

#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "grpcpp/ext/proto_server_reflection_plugin.h"
#include "grpcpp/health_check_service_interface.h"
#include "server/grpc_status.h"

namespace navchat::server {
namespace {

void ToProto(const SessionView& v, v1::Observation* o) {
  const sim::Scene& scene = v.state.scene();
  o->set_session_id(v.id);
  o->set_scan(scene.scan());
  o->set_viewpoint(scene.viewpoint(v.state.viewpoint()).id);
  o->set_heading(v.state.heading());
  o->set_elevation(v.state.elevation());
  o->set_view_index(v.state.view_index());
  o->set_steps(v.state.steps());
  o->set_stopped(v.state.stopped());
  for (const sim::NavigableEntry& e : v.state.Navigable()) {
    v1::NavigableViewpoint* n = o->add_navigable();
    n->set_viewpoint(scene.viewpoint(e.viewpoint).id);
    n->set_rel_heading(e.rel_heading);
    n->set_rel_elevation(e.rel_elevation);
    n->set_distance(e.distance);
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

}  // namespace

absl::StatusOr<Principal> SimulatorService::Caller(const grpc::ServerContext* context) const {
  const auto& md = context->client_metadata();
  auto it = md.find("authorization");
  if (it == md.end()) return auth_->Authenticate("");
  return auth_->Authenticate(absl::string_view(it->second.data(), it->second.size()));
}

#define NAVCHAT_CALLER(var)                          \
  absl::StatusOr<Principal> var = Caller(context);   \
  if (!var.ok()) return ToGrpc(var.status())

grpc::Status SimulatorService::ListScenes(grpc::ServerContext* context, const v1::ListScenesRequest*,
                                          v1::ListScenesResponse* response) {
  NAVCHAT_CALLER(who);
  for (const auto& scene : core_->world().scenes()) {
    v1::Scene* s = response->add_scenes();
    s->set_scan(scene->scan());
    s->set_viewpoints(scene->num_included());
    s->set_edges(scene->num_edges());
    s->set_floors(scene->num_floors());
    s->set_rooms(static_cast<int>(scene->rooms().size()));
  }
  return grpc::Status::OK;
}

grpc::Status SimulatorService::ListEpisodes(grpc::ServerContext* context, const v1::ListEpisodesRequest* request,
                                            v1::ListEpisodesResponse* response) {
  NAVCHAT_CALLER(who);
  int offset = 0;
  if (!request->page_token().empty() && !absl::SimpleAtoi(request->page_token(), &offset)) {
    return ToGrpc(absl::InvalidArgumentError(absl::StrCat("page_token: '", request->page_token(), "' is not a token from this server")));
  }
  absl::StatusOr<SimulatorCore::EpisodePage> page = core_->ListEpisodes(request->split(), offset, request->page_size());
  if (!page.ok()) return ToGrpc(page.status());
  for (const auto& [view, split, episode_id] : page->episodes) {
    const sim::Scene& scene = *core_->world().Find(view->scan);
    v1::Episode* e = response->add_episodes();
    e->set_episode_id(*episode_id);
    e->set_split(*split);
    e->set_scan(view->scan);
    e->set_target(view->target);
    e->set_start_viewpoint(scene.viewpoint(view->start_viewpoint).id);
    e->set_start_heading(view->start_heading);
    for (const sim::DialogTurn& t : view->history) {
      v1::DialogTurn* d = e->add_history();
      d->set_speaker(t.speaker == sim::Speaker::kNavigator ? "navigator" : "guide");
      d->set_nav_idx(t.nav_idx);
      d->set_message(t.message);
    }
    for (int v : view->nav_history) e->add_nav_history(scene.viewpoint(v).id);
  }
  if (page->next_offset >= 0) response->set_next_page_token(absl::StrCat(page->next_offset));
  return grpc::Status::OK;
}

grpc::Status SimulatorService::StartSession(grpc::ServerContext* context, const v1::StartSessionRequest* request,
                                            v1::StartSessionResponse* response) {
  NAVCHAT_CALLER(who);
  absl::StatusOr<SessionView> v = core_->Start(*who, request->episode_id(), request->guide());
  if (!v.ok()) return ToGrpc(v.status());
  ToProto(*v, response->mutable_observation());
  return grpc::Status::OK;
}

grpc::Status SimulatorService::Observe(grpc::ServerContext* context, const v1::ObserveRequest* request,
                                       v1::ObserveResponse* response) {
  NAVCHAT_CALLER(who);
  absl::StatusOr<SessionView> v = core_->Observe(*who, request->session_id());
  if (!v.ok()) return ToGrpc(v.status());
  ToProto(*v, response->mutable_observation());
  return grpc::Status::OK;
}

grpc::Status SimulatorService::Act(grpc::ServerContext* context, const v1::ActRequest* request,
                                   v1::ActResponse* response) {
  NAVCHAT_CALLER(who);
  absl::StatusOr<sim::Action> action = FromProto(request->action());
  if (!action.ok()) return ToGrpc(action.status());
  absl::StatusOr<SessionView> v = core_->Act(*who, request->session_id(), *action);
  if (!v.ok()) return ToGrpc(v.status());
  ToProto(*v, response->mutable_observation());
  return grpc::Status::OK;
}

grpc::Status SimulatorService::ActBatch(grpc::ServerContext* context, const v1::ActBatchRequest* request,
                                        v1::ActBatchResponse* response) {
  NAVCHAT_CALLER(who);
  if (request->acts_size() > core_->options().max_batch) {
    return ToGrpc(absl::ResourceExhaustedError(
        absl::StrCat("acts: ", request->acts_size(), " items, at most ", core_->options().max_batch, " per call")));
  }
  for (const v1::ActRequest& act : request->acts()) {
    if (context->IsCancelled()) return grpc::Status(grpc::StatusCode::CANCELLED, "ActBatch cancelled by the client");
    v1::ActResult* result = response->add_results();
    absl::StatusOr<sim::Action> action = FromProto(act.action());
    absl::StatusOr<SessionView> v = action.ok() ? core_->Act(*who, act.session_id(), *action)
                                                : absl::StatusOr<SessionView>(action.status());
    if (v.ok()) {
      ToProto(*v, result->mutable_observation());
    } else {
      result->set_code(static_cast<int>(v.status().code()));
      result->set_error(std::string(v.status().message()));
    }
  }
  return grpc::Status::OK;
}

grpc::Status SimulatorService::Fork(grpc::ServerContext* context, const v1::ForkRequest* request,
                                    v1::ForkResponse* response) {
  NAVCHAT_CALLER(who);
  absl::StatusOr<std::vector<SessionView>> copies = core_->Fork(*who, request->session_id(), request->count());
  if (!copies.ok()) return ToGrpc(copies.status());
  for (const SessionView& v : *copies) ToProto(v, response->add_observations());
  return grpc::Status::OK;
}

grpc::Status SimulatorService::Close(grpc::ServerContext* context, const v1::CloseRequest* request,
                                     v1::CloseResponse* response) {
  NAVCHAT_CALLER(who);
  absl::StatusOr<int> closed =
      core_->Close(*who, std::vector<std::string>(request->session_ids().begin(), request->session_ids().end()));
  if (!closed.ok()) return ToGrpc(closed.status());
  response->set_closed(*closed);
  return grpc::Status::OK;
}

grpc::Status SimulatorService::PlannerView(grpc::ServerContext* context, const v1::PlannerViewRequest* request,
                                           v1::PlannerViewResponse* response) {
  NAVCHAT_CALLER(who);
  absl::StatusOr<PlannerResult> r = core_->Planner(*who, request->session_id(), request->hops());
  if (!r.ok()) return ToGrpc(r.status());
  for (size_t k = 0; k < r->path.size(); ++k) {
    response->add_path(r->views[k].scene().viewpoint(r->path[k]).id);
    ToProto(SessionView{request->session_id(), r->views[k]}, response->add_steps());
  }
  return grpc::Status::OK;
}

grpc::Status SimulatorService::Score(grpc::ServerContext* context, const v1::ScoreRequest* request,
                                     v1::ScoreResponse* response) {
  NAVCHAT_CALLER(who);
  absl::StatusOr<sim::ItemScore> s = core_->Score(*who, request->session_id());
  if (!s.ok()) return ToGrpc(s.status());
  v1::Score* out = response->mutable_score();
  out->set_goal_progress(s->goal_progress);
  out->set_oracle_goal_progress(s->oracle_goal_progress);
  out->set_ceiling(s->ceiling);
  out->set_nav_error(s->nav_error);
  out->set_oracle_nav_error(s->oracle_nav_error);
  out->set_success(s->success);
  out->set_oracle_success(s->oracle_success);
  out->set_spl(s->spl);
  out->set_path_length(s->path_length);
  for (double g : s->gp_curve) out->add_gp_curve(g);
  return grpc::Status::OK;
}

#undef NAVCHAT_CALLER

absl::StatusOr<std::unique_ptr<Server>> Server::BuildAndStart(const Options& options,
                                                              std::unique_ptr<SimulatorCore> core,
                                                              Authenticator auth) {
  auto server = std::unique_ptr<Server>(new Server());
  server->core_ = std::move(core);
  server->auth_ = std::make_unique<Authenticator>(std::move(auth));
  server->service_ = std::make_unique<SimulatorService>(server->core_.get(), server->auth_.get());
  grpc::EnableDefaultHealthCheckService(true);
  grpc::reflection::InitProtoReflectionServerBuilderPlugin();
  grpc::ServerBuilder builder;
  builder.AddListeningPort(options.address, grpc::InsecureServerCredentials(), &server->port_);
  builder.SetMaxReceiveMessageSize(options.max_message_bytes);
  builder.SetMaxSendMessageSize(options.max_message_bytes);
  builder.RegisterService(server->service_.get());
  server->server_ = builder.BuildAndStart();
  if (server->server_ == nullptr || server->port_ == 0) {
    return absl::UnavailableError(absl::StrCat("cannot listen on ", options.address));
  }
  return server;
}

void Server::Shutdown(absl::Duration deadline) {
  server_->Shutdown(std::chrono::system_clock::now() + absl::ToChronoSeconds(deadline));
}

}  // namespace navchat::server
