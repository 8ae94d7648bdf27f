#include "server/simulator_service.h"

#include <spdlog/spdlog.h>

#include <algorithm>
#include <chrono>

#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "rpc/serve.h"
#include "rpc/status.h"
#include "server/convert.h"
#include "simulator/json_util.h"

namespace navchat::server {
namespace {

grpc::Status Refused(const absl::Status& status) { return rpc::ToGrpc(status); }

}  // namespace

// The order of MethodNames().
enum SimulatorService::Method : int {
  kListScenes, kListEpisodes, kStartSession, kObserve, kAct, kActBatch, kFork, kClose, kPlannerView, kScore,
  kPlay, kExportSession, kResumeSession, kLoadEpisodes, kCreateRun,
};

std::vector<std::string> SimulatorService::MethodNames() {
  return {"ListScenes", "ListEpisodes", "StartSession", "Observe", "Act", "ActBatch", "Fork", "Close",
          "PlannerView", "Score", "Play", "ExportSession", "ResumeSession", "LoadEpisodes", "CreateRun"};
}

void SimulatorService::ToProto(const SessionView& v, v1::Observation* o) const {
  server::ToProto(v.id, v.state, o);
  if (v.snapshot.has_value()) {
    const absl::Time now = absl::Now();
    o->set_state(signer_->Sign(*v.snapshot, now, now + token_ttl_));
  }
}

bool SimulatorService::ClientHeld(const grpc::ServerContext* context) {
  return context->client_metadata().count("navchat-client-held") > 0;
}

absl::Status SimulatorService::AdoptState(const std::string& session_id, const std::string& state) const {
  if (state.empty()) return absl::OkStatus();
  absl::StatusOr<SessionSnapshot> snapshot = signer_->Verify(state, absl::Now());
  if (!snapshot.ok()) return absl::Status(snapshot.status().code(), absl::StrCat("state: ", snapshot.status().message()));
  if (snapshot->id != session_id) {
    return absl::InvalidArgumentError(absl::StrCat("state: the state of session '", snapshot->id, "', not of '", session_id, "'"));
  }
  return core_->Adopt(*snapshot);
}

absl::StatusOr<GameTokenSigner::Game> SimulatorService::VerifyGame(absl::string_view token) const {
  if (game_tokens_ == nullptr) {
    return absl::UnauthenticatedError(
        "game token: this simulator verifies no game tokens: start it with --game-token-key-file (the key "
        "navchat-coordinator --game-token-key-file mints them with)");
  }
  absl::StatusOr<GameTokenSigner::Game> game = game_tokens_->Verify(token, absl::Now());
  if (!game.ok()) return absl::UnauthenticatedError(game.status().message());
  return game;
}

absl::StatusOr<Principal> SimulatorService::PrincipalOf(absl::string_view token) const {
  if (GameTokenSigner::IsGameToken(token)) {
    absl::StatusOr<GameTokenSigner::Game> game = VerifyGame(token);
    if (!game.ok()) return game.status();
    Principal p;
    p.name = absl::StrCat("game:", game->game);
    p.role = Role::kNavigator;
    p.game = game->game;
    p.coordinator = game->coordinator;
    return p;
  }
  absl::StatusOr<rpc::Principal> who = auth_->Authenticate(absl::StrCat("Bearer ", token));
  if (!who.ok()) return who.status();
  return Principal::Of(*std::move(who));
}

absl::StatusOr<Principal> SimulatorService::Caller(const grpc::ServerContext* context) const {
  const auto& md = context->client_metadata();
  auto it = md.find("authorization");
  const absl::string_view header = it == md.end() ? "" : absl::string_view(it->second.data(), it->second.size());
  absl::StatusOr<Principal> who;
  if (header.substr(0, 7) == "Bearer " && GameTokenSigner::IsGameToken(header.substr(7))) {
    who = PrincipalOf(header.substr(7));
  } else {
    absl::StatusOr<rpc::Principal> p = auth_->Authenticate(header);
    if (!p.ok()) return p.status();
    who = Principal::Of(*std::move(p));
  }
  if (who.ok()) who->keeps_states = ClientHeld(context);
  return who;
}

absl::Status SimulatorService::OpenStream(const Principal& who, grpc::ServerContext* context) {
  absl::MutexLock lock(&streams_mu_);
  if (static_cast<int>(open_.size()) >= streams_.total) {
    return absl::ResourceExhaustedError(absl::StrCat("Play: the server has its limit of ", streams_.total,
                                                     " open streams; use unary calls or try later"));
  }
  int& mine = streams_per_[who.name];
  if (mine >= streams_.per_credential) {
    return absl::ResourceExhaustedError(absl::StrCat("Play: '", who.name, "' has its limit of ", streams_.per_credential,
                                                     " open streams (--max-streams-per-credential); close one"));
  }
  ++mine;
  open_[context] = absl::Now();
  return absl::OkStatus();
}

void SimulatorService::CloseStream(const Principal& who, grpc::ServerContext* context) {
  absl::MutexLock lock(&streams_mu_);
  open_.erase(context);
  auto it = streams_per_.find(who.name);
  if (it != streams_per_.end() && --it->second <= 0) streams_per_.erase(it);
}

void SimulatorService::TouchStream(grpc::ServerContext* context) {
  absl::MutexLock lock(&streams_mu_);
  auto it = open_.find(context);
  if (it != open_.end()) it->second = absl::Now();
}

int SimulatorService::CloseIdleStreams() {
  const absl::Time now = absl::Now();
  int closed = 0;
  absl::MutexLock lock(&streams_mu_);  // held while cancelling: a stream leaves open_ before its context dies
  for (auto& [context, last] : open_) {
    if (now - last > streams_.idle) {
      context->TryCancel();
      last = absl::InfiniteFuture();  // cancelled once
      ++closed;
    }
  }
  return closed;
}

int SimulatorService::open_streams() const {
  absl::MutexLock lock(&streams_mu_);
  return static_cast<int>(open_.size());
}

template <typename Body>
grpc::Status SimulatorService::Handle(Method method, grpc::ServerContext* context, Body&& body) {
  const absl::Time start = absl::Now();
  grpc::Status status;
  absl::StatusOr<Principal> who = Caller(context);
  if (!who.ok()) {
    status = rpc::ToGrpc(who.status());
  } else if (context->deadline() <= std::chrono::system_clock::now()) {
    status = grpc::Status(grpc::StatusCode::DEADLINE_EXCEEDED,
                          absl::StrCat(MethodNames()[method], ": the call's deadline passed before it could start"));
  } else {
    status = body(*who);
  }
  const absl::Duration latency = absl::Now() - start;
  metrics_->Record(method, status.error_code(), latency);
  if (!status.ok()) {
    spdlog::debug("{} by '{}' from {}: code {}: {}", MethodNames()[method], who.ok() ? who->name : "?",
                  context->peer(), static_cast<int>(status.error_code()), status.error_message());
  }
  if (status.error_code() == grpc::StatusCode::INTERNAL) {
    spdlog::error("{}: internal error: {}", MethodNames()[method], status.error_message());
  }
  return status;
}

grpc::Status SimulatorService::ListScenes(grpc::ServerContext* context, const v1::ListScenesRequest*,
                                          v1::ListScenesResponse* response) {
  return Handle(kListScenes, context, [&](const Principal&) {
    for (const auto& scene : core_->world().scenes()) {
      v1::Scene* s = response->add_scenes();
      s->set_scan(scene->scan());
      s->set_viewpoints(scene->num_included());
      s->set_edges(scene->num_edges());
      s->set_floors(scene->num_floors());
      s->set_rooms(static_cast<int>(scene->rooms().size()));
    }
    return grpc::Status::OK;
  });
}

grpc::Status SimulatorService::ListEpisodes(grpc::ServerContext* context, const v1::ListEpisodesRequest* request,
                                            v1::ListEpisodesResponse* response) {
  return Handle(kListEpisodes, context, [&](const Principal&) {
    int offset = 0;
    if (!request->page_token().empty() && !absl::SimpleAtoi(request->page_token(), &offset)) {
      return Refused(absl::InvalidArgumentError(
          absl::StrCat("page_token: '", request->page_token(), "' is not a token from this server")));
    }
    absl::StatusOr<SimulatorCore::EpisodePage> page =
        core_->ListEpisodes(request->split(), offset, request->page_size());
    if (!page.ok()) return Refused(page.status());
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
  });
}

// A handler whose result is one session view.
#define NAVCHAT_VIEW_RPC(method, Request, Response, call)                                                 \
  grpc::Status SimulatorService::method(grpc::ServerContext* context, const v1::Request* request,       \
                                        v1::Response* response) {                                       \
    return Handle(k##method, context, [&](const Principal& who) {                                       \
      absl::StatusOr<SessionView> v = call;                                                             \
      if (!v.ok()) return Refused(v.status());                                                          \
      ToProto(*v, response->mutable_observation());                                                     \
      return grpc::Status::OK;                                                                          \
    });                                                                                                 \
  }

NAVCHAT_VIEW_RPC(StartSession, StartSessionRequest, StartSessionResponse, StartOn(who, *request))
NAVCHAT_VIEW_RPC(Observe, ObserveRequest, ObserveResponse, ObserveOn(who, request->session_id(), request->state()))
NAVCHAT_VIEW_RPC(Act, ActRequest, ActResponse, ActOn(who, request->session_id(), request->action(), request->state()))
NAVCHAT_VIEW_RPC(ResumeSession, ResumeSessionRequest, ResumeSessionResponse, Resume(who, request->token()))
#undef NAVCHAT_VIEW_RPC

absl::StatusOr<SessionView> SimulatorService::StartOn(const Principal& who, const v1::StartSessionRequest& request) {
  const GuideRules rules{request.rules().ask_every(), request.rules().max_exchanges(),
                         request.rules().answers_per_question()};
  std::string game;
  if (!request.game_token().empty()) {
    absl::StatusOr<GameTokenSigner::Game> g = VerifyGame(request.game_token());
    if (!g.ok()) return absl::Status(g.status().code(), absl::StrCat("StartSession: ", g.status().message()));
    if (!g->coordinator) {
      return absl::PermissionDeniedError(
          "StartSession: game_token: a game's navigator token; its session is started with the coordinator's own");
    }
    game = g->game;
  }
  return core_->Start(who, request.episode_id(), request.guide(), request.run_id(), rules, game);
}

absl::StatusOr<SessionView> SimulatorService::ObserveOn(const Principal& who, const std::string& session_id,
                                                        const std::string& state) {
  if (absl::Status st = AdoptState(session_id, state); !st.ok()) return st;
  return core_->Observe(who, session_id);
}

absl::StatusOr<SessionView> SimulatorService::ActOn(const Principal& who, const std::string& session_id,
                                                    v1::Action action, const std::string& state) {
  absl::StatusOr<sim::Action> a = FromProto(action);
  if (!a.ok()) return a.status();
  if (absl::Status st = AdoptState(session_id, state); !st.ok()) return st;
  return core_->Act(who, session_id, *a);
}

absl::StatusOr<SessionView> SimulatorService::Resume(const Principal& who, const std::string& token) {
  absl::StatusOr<SessionSnapshot> snapshot = signer_->Verify(token, absl::Now());
  if (!snapshot.ok()) return snapshot.status();
  return core_->Resume(who, *snapshot);
}

grpc::Status SimulatorService::ActBatch(grpc::ServerContext* context, const v1::ActBatchRequest* request,
                                        v1::ActBatchResponse* response) {
  return Handle(kActBatch, context, [&](const Principal& who) {
    if (request->acts_size() > core_->options().max_batch) {
      return Refused(absl::ResourceExhaustedError(
          absl::StrCat("acts: ", request->acts_size(), " items, at most ", core_->options().max_batch, " per call")));
    }
    response->mutable_results()->Reserve(request->acts_size());
    int k = 0;
    for (const v1::ActRequest& act : request->acts()) {
      // Checked every 256 items (the check is not free). The sessions keep the actions applied so far;
      // Observe tells where each one is.
      if (++k % 256 == 0 && context->IsCancelled()) {
        return grpc::Status(grpc::StatusCode::CANCELLED, "ActBatch cancelled by the client");
      }
      v1::ActResult* result = response->add_results();
      absl::StatusOr<SessionView> v = ActOn(who, act.session_id(), act.action(), act.state());
      if (v.ok()) {
        ToProto(*v, result->mutable_observation());
      } else {
        result->set_code(static_cast<int>(v.status().code()));
        result->set_error(std::string(v.status().message()));
      }
    }
    return grpc::Status::OK;
  });
}

grpc::Status SimulatorService::Play(grpc::ServerContext* context,
                                    grpc::ServerReaderWriter<v1::PlayResponse, v1::PlayRequest>* stream) {
  return Handle(kPlay, context, [&](const Principal& who) {
    if (absl::Status st = who.role == Role::kNavigator || who.role == Role::kAdmin
                              ? absl::OkStatus()
                              : absl::PermissionDeniedError(absl::StrCat("Play needs the navigator role; '", who.name,
                                                                         "' is a ", RoleName(who.role)));
        !st.ok()) {
      return Refused(st);
    }
    if (absl::Status st = OpenStream(who, context); !st.ok()) return Refused(st);
    struct Release {
      SimulatorService* service;
      const Principal& who;
      grpc::ServerContext* context;
      ~Release() { service->CloseStream(who, context); }
    } release{this, who, context};
    v1::PlayRequest request;
    v1::PlayResponse response;
    while (stream->Read(&request)) {
      TouchStream(context);
      response.Clear();
      absl::StatusOr<SessionView> v = request.action() == v1::ACTION_UNSPECIFIED
                                          ? ObserveOn(who, request.session_id(), request.state())
                                          : ActOn(who, request.session_id(), request.action(), request.state());
      if (v.ok()) {
        ToProto(*v, response.mutable_observation());
      } else {
        response.set_code(static_cast<int>(v.status().code()));
        response.set_error(std::string(v.status().message()));
      }
      if (!stream->Write(response)) break;
    }
    if (context->IsCancelled()) return grpc::Status(grpc::StatusCode::CANCELLED, "Play cancelled (by the client, or idle past --stream-idle-seconds)");
    return grpc::Status::OK;
  });
}

grpc::Status SimulatorService::Fork(grpc::ServerContext* context, const v1::ForkRequest* request,
                                    v1::ForkResponse* response) {
  return Handle(kFork, context, [&](const Principal& who) {
    if (absl::Status st = AdoptState(request->session_id(), request->state()); !st.ok()) return Refused(st);
    absl::StatusOr<std::vector<SessionView>> copies = core_->Fork(who, request->session_id(), request->count());
    if (!copies.ok()) return Refused(copies.status());
    for (const SessionView& v : *copies) ToProto(v, response->add_observations());
    return grpc::Status::OK;
  });
}

grpc::Status SimulatorService::Close(grpc::ServerContext* context, const v1::CloseRequest* request,
                                     v1::CloseResponse* response) {
  return Handle(kClose, context, [&](const Principal& who) {
    absl::StatusOr<int> closed =
        core_->Close(who, std::vector<std::string>(request->session_ids().begin(), request->session_ids().end()),
                     who.keeps_states);
    if (!closed.ok()) return Refused(closed.status());
    response->set_closed(*closed);
    return grpc::Status::OK;
  });
}

grpc::Status SimulatorService::PlannerView(grpc::ServerContext* context, const v1::PlannerViewRequest* request,
                                           v1::PlannerViewResponse* response) {
  return Handle(kPlannerView, context, [&](const Principal& who) {
    std::optional<Principal> asker;
    if (!request->asker().empty()) {
      absl::StatusOr<Principal> a = PrincipalOf(request->asker());
      if (!a.ok()) return Refused(absl::UnauthenticatedError(absl::StrCat("PlannerView: asker: ", a.status().message())));
      asker = *std::move(a);
    }
    if (absl::Status st = AdoptState(request->session_id(), request->state()); !st.ok()) return Refused(st);
    absl::StatusOr<PlannerResult> r =
        core_->Planner(who, request->session_id(), request->hops(), asker ? &*asker : nullptr);
    if (!r.ok()) return Refused(r.status());
    server::ToProto(request->session_id(), *r, response);
    if (r->snapshot.has_value()) {
      const absl::Time now = absl::Now();
      response->set_state(signer_->Sign(*r->snapshot, now, now + token_ttl_));
    }
    return grpc::Status::OK;
  });
}

grpc::Status SimulatorService::Score(grpc::ServerContext* context, const v1::ScoreRequest* request,
                                     v1::ScoreResponse* response) {
  return Handle(kScore, context, [&](const Principal& who) {
    if (absl::Status st = AdoptState(request->session_id(), request->state()); !st.ok()) return Refused(st);
    absl::StatusOr<sim::ItemScore> s = core_->Score(who, request->session_id());
    if (!s.ok()) return Refused(s.status());
    server::ToProto(*s, response->mutable_score());
    return grpc::Status::OK;
  });
}

grpc::Status SimulatorService::CreateRun(grpc::ServerContext* context, const v1::CreateRunRequest* request,
                                         v1::Run* response) {
  return Handle(kCreateRun, context, [&](const Principal& who) {
    absl::StatusOr<RunInfo> run = core_->CreateRun(who, request->split(), request->max_actions());
    if (!run.ok()) return Refused(run.status());
    response->set_run_id(run->id);
    response->set_split(run->split);
    response->set_evaluator(run->evaluator);
    response->set_created_unix(absl::ToUnixSeconds(run->created));
    response->set_max_actions(run->max_actions);
    response->set_hidden(run->hidden);
    return grpc::Status::OK;
  });
}

grpc::Status SimulatorService::ExportSession(grpc::ServerContext* context, const v1::ExportSessionRequest* request,
                                             v1::ExportSessionResponse* response) {
  return Handle(kExportSession, context, [&](const Principal& who) {
    if (absl::Status st = AdoptState(request->session_id(), request->state()); !st.ok()) return Refused(st);
    absl::StatusOr<SessionSnapshot> snapshot = core_->Export(who, request->session_id(), request->close());
    if (!snapshot.ok()) return Refused(snapshot.status());
    const absl::Time now = absl::Now();
    response->set_token(signer_->Sign(*snapshot, now, now + token_ttl_));
    response->set_expires_unix(absl::ToUnixSeconds(now + token_ttl_));
    return grpc::Status::OK;
  });
}

grpc::Status SimulatorService::LoadEpisodes(grpc::ServerContext* context, const v1::LoadEpisodesRequest* request,
                                            v1::LoadEpisodesResponse* response) {
  return Handle(kLoadEpisodes, context, [&](const Principal& who) {
    if (who.role != Role::kAdmin) {
      return Refused(absl::PermissionDeniedError(
          absl::StrCat("LoadEpisodes needs the admin role; '", who.name, "' is a ", RoleName(who.role))));
    }
    absl::StatusOr<std::vector<sim::Episode>> episodes =
        sim::ParseEpisodes(request->json(), absl::StrCat("LoadEpisodes(split '", request->split(), "').json"),
                           core_->world());
    if (!episodes.ok()) return Refused(episodes.status());
    absl::StatusOr<int> n = core_->LoadSplit(who, request->split(), *std::move(episodes), request->hidden());
    if (!n.ok()) return Refused(n.status());
    spdlog::info("'{}' loaded {} episodes as split '{}'{}", who.name, *n, request->split(),
                 request->hidden() ? " (hidden)" : "");
    response->set_episodes(*n);
    return grpc::Status::OK;
  });
}

absl::StatusOr<std::unique_ptr<Server>> Server::BuildAndStart(const Options& options,
                                                              std::unique_ptr<SimulatorCore> core,
                                                              Authenticator auth, TokenSigner signer) {
  auto server = std::unique_ptr<Server>(new Server());
  server->core_ = std::move(core);
  server->auth_ = std::make_unique<Authenticator>(std::move(auth));
  server->signer_ = std::make_unique<TokenSigner>(std::move(signer));
  server->game_tokens_ = options.game_tokens;
  const TokenSigner* sign = server->signer_.get();
  server->core_->EnableStates(
      [sign](const RunInfo& run) { return sign->SignRun(run, run.id); },
      [sign](const std::string& id) { return sign->VerifyRun(id); });
  server->metrics_ = std::make_unique<RpcMetrics>(SimulatorService::MethodNames());
  const SimulatorCore* c = server->core_.get();
  server->metrics_->AddExtra({"navchat_sessions", "Sessions held now.", "gauge",
                              [c] { return static_cast<double>(c->num_sessions()); }});
  server->metrics_->AddExtra({"navchat_sessions_client_held", "Sessions held now whose clients keep their states.",
                              "gauge", [c] { return static_cast<double>(c->num_client_held()); }});
  const std::pair<const char*, const std::atomic<uint64_t>*> counters[] = {
      {"started", &c->counters().started}, {"forked", &c->counters().forked},   {"resumed", &c->counters().resumed},
      {"closed", &c->counters().closed},   {"expired", &c->counters().expired}, {"actions", &c->counters().actions},
      {"adopted", &c->counters().adopted}, {"evicted", &c->counters().evicted}};
  for (const auto& [name, counter] : counters) {
    server->metrics_->AddExtra({absl::StrCat("navchat_sessions_", name, "_total"),
                                absl::StrCat("Sessions ", name, " (actions: actions applied)."), "counter",
                                [c = counter] { return static_cast<double>(c->load()); }});
  }
  StreamLimits streams = options.streams;
  if (streams.per_credential <= 0) streams.per_credential = std::max(1, options.listen.max_threads / 8);
  if (streams.total <= 0) streams.total = std::max(1, options.listen.max_threads / 2);
  server->service_ = std::make_unique<SimulatorService>(server->core_.get(), server->auth_.get(),
                                                        server->signer_.get(), server->metrics_.get(),
                                                        options.token_ttl, streams, server->game_tokens_.get());
  SimulatorService* svc = server->service_.get();
  server->metrics_->AddExtra({"navchat_play_streams", "Play streams open now.", "gauge",
                              [svc] { return static_cast<double>(svc->open_streams()); }});
  std::vector<grpc::Service*> services = {server->service_.get()};
  services.insert(services.end(), options.extra_services.begin(), options.extra_services.end());
  rpc::ListenOptions listen = options.listen;
  listen.metrics_services.clear();
  listen.metrics = server->metrics_.get();
  absl::StatusOr<std::unique_ptr<rpc::Serving>> started = rpc::Serving::Start(listen, services);
  if (!started.ok()) return started.status();
  server->serving_ = *std::move(started);
  server->port_ = server->serving_->port();
  const absl::Duration sweep = std::clamp(server->core_->options().idle_timeout / 4, absl::Seconds(1), absl::Minutes(1));
  server->sweeper_ = std::thread([s = server.get(), sweep] {
    while (!s->stop_sweeper_.WaitForNotificationWithTimeout(sweep)) s->core_->ExpireIdle();
  });
  const absl::Duration reap = std::clamp(streams.idle / 4, absl::Milliseconds(50), absl::Seconds(1));
  server->reaper_ = std::thread([s = server.get(), reap] {
    while (!s->stop_sweeper_.WaitForNotificationWithTimeout(reap)) s->service_->CloseIdleStreams();
  });
  return server;
}

void Server::Shutdown(absl::Duration deadline) { serving_->Shutdown(deadline); }

Server::~Server() {
  if (!stop_sweeper_.HasBeenNotified()) stop_sweeper_.Notify();
  if (sweeper_.joinable()) sweeper_.join();
  if (reaper_.joinable()) reaper_.join();
}

}  // namespace navchat::server
