#include "engine/convert.h"

#include "absl/strings/str_cat.h"
#include "rpc/status.h"

namespace navchat::engine {

std::string SpeakerName(Speaker speaker) {
  switch (speaker) {
    case Speaker::kNavigator: return "navigator";
    case Speaker::kGuide: return "guide";
  }
  return "navigator";
}

absl::StatusOr<Speaker> ParseSpeaker(absl::string_view name, absl::string_view field) {
  if (name == "navigator") return Speaker::kNavigator;
  if (name == "guide") return Speaker::kGuide;
  return absl::InvalidArgumentError(absl::StrCat(field, ": '", name, "', expected navigator or guide"));
}

void AddTurns(const std::vector<Turn>& turns, google::protobuf::RepeatedPtrField<v1::DialogTurn>* out) {
  for (const Turn& t : turns) {
    v1::DialogTurn* d = out->Add();
    d->set_speaker(SpeakerName(t.speaker));
    d->set_message(t.text);
    d->set_nav_idx(t.nav_idx);
  }
}

absl::StatusOr<std::vector<Turn>> ParseTurns(const google::protobuf::RepeatedPtrField<v1::DialogTurn>& turns) {
  std::vector<Turn> out;
  for (int i = 0; i < turns.size(); ++i) {
    const v1::DialogTurn& t = turns[i];
    absl::StatusOr<Speaker> speaker = ParseSpeaker(t.speaker(), absl::StrCat("dialogue[", i, "].speaker"));
    if (!speaker.ok()) return speaker.status();
    out.push_back({*speaker, t.message(), t.nav_idx()});
  }
  return out;
}

v1::AskRequest ToProto(const AskRequest& r) {
  v1::AskRequest p;
  p.set_session_id(r.session);
  p.set_target(r.target);
  p.set_turn(r.turn);
  p.set_session_state(r.session_state);
  p.set_n(r.n);
  p.set_temperature(r.temperature);
  p.set_seed(r.seed);
  return p;
}

AskRequest FromProto(const v1::AskRequest& p) {
  AskRequest r{p.session_id(), p.target(), p.turn(), std::max(1, p.n()), p.temperature() > 0 ? p.temperature() : 0.6,
               p.seed()};
  r.session_state = p.session_state();
  return r;
}

v1::AnswerRequest ToProto(const AnswerRequest& r) {
  v1::AnswerRequest p;
  p.set_session_id(r.session);
  p.set_target(r.target);
  p.set_question(r.question);
  p.set_session_state(r.session_state);
  p.set_n(r.n);
  p.set_temperature(r.temperature);
  p.set_seed(r.seed);
  AddTurns(r.dialogue, p.mutable_dialogue());
  return p;
}

absl::StatusOr<AnswerRequest> FromProto(const v1::AnswerRequest& p) {
  AnswerRequest r{p.session_id(), p.target(), p.question(), std::max(1, p.n()),
                  p.temperature() > 0 ? p.temperature() : 0.6, p.seed()};
  r.session_state = p.session_state();
  absl::StatusOr<std::vector<Turn>> turns = ParseTurns(p.dialogue());
  if (!turns.ok()) return turns.status();
  r.dialogue = *std::move(turns);
  return r;
}

v1::RolloutRequest ToProto(const RolloutRequest& r) {
  v1::RolloutRequest p;
  p.set_session_id(r.session);
  p.set_target(r.target);
  AddTurns(r.dialogue, p.mutable_dialogue());
  p.set_history(r.history);
  p.set_state(r.state);
  p.set_max_actions(r.max_actions);
  p.set_seed(r.seed);
  p.set_sample(r.sample);
  p.set_keep_state_after(r.keep_state_after);
  p.set_questions_left(r.questions_left);
  p.set_session_state(r.session_state);
  p.set_next_entropy(r.next_entropy);
  return p;
}

absl::StatusOr<RolloutRequest> FromProto(const v1::RolloutRequest& p) {
  RolloutRequest r;
  r.session = p.session_id();
  r.target = p.target();
  absl::StatusOr<std::vector<Turn>> turns = ParseTurns(p.dialogue());
  if (!turns.ok()) return turns.status();
  r.dialogue = *std::move(turns);
  r.history = p.history();
  r.state = p.state();
  r.max_actions = p.max_actions();
  r.sample = p.sample();
  r.seed = p.seed();
  r.keep_state_after = p.keep_state_after();
  r.questions_left = p.questions_left();
  r.session_state = p.session_state();
  r.next_entropy = p.next_entropy();
  return r;
}

v1::RolloutResponse ToProto(const RolloutResult& r) {
  v1::RolloutResponse p;
  for (v1::Action a : r.actions) p.add_actions(a);
  for (double lp : r.log_probs) p.add_log_probs(lp);
  for (const v1::Observation& o : r.observations) *p.add_observations() = o;
  p.set_state(r.state);
  p.set_kept_state(r.kept_state);
  p.set_stopped(r.stopped);
  p.set_ask(r.ask);
  for (double h : r.entropies) p.add_entropies(h);
  if (r.next_entropy) p.set_next_entropy(*r.next_entropy);
  return p;
}

RolloutResult FromProto(const v1::RolloutResponse& p) {
  RolloutResult r;
  for (int a : p.actions()) r.actions.push_back(static_cast<v1::Action>(a));
  r.log_probs.assign(p.log_probs().begin(), p.log_probs().end());
  r.observations.assign(p.observations().begin(), p.observations().end());
  r.state = p.state();
  r.kept_state = p.kept_state();
  r.stopped = p.stopped();
  r.ask = p.ask();
  r.entropies.assign(p.entropies().begin(), p.entropies().end());
  if (p.has_next_entropy()) r.next_entropy = p.next_entropy();
  return r;
}

void ToProto(const std::vector<Utterance>& utterances, google::protobuf::RepeatedPtrField<v1::Utterance>* out) {
  for (const Utterance& u : utterances) {
    v1::Utterance* p = out->Add();
    p->set_text(u.text);
    p->set_log_prob(u.log_prob);
  }
}

std::vector<Utterance> FromProto(const google::protobuf::RepeatedPtrField<v1::Utterance>& utterances) {
  std::vector<Utterance> out;
  for (const v1::Utterance& u : utterances) out.push_back({u.text(), u.log_prob()});
  return out;
}

absl::StatusOr<sim::NavState> StateOf(const sim::World& world, const v1::Observation& o) {
  const sim::Scene* scene = world.Find(o.scan());
  if (scene == nullptr) {
    return absl::FailedPreconditionError(absl::StrCat("scan ", o.scan(), " is not in this agent's world (--data)"));
  }
  const std::optional<int> vp = scene->Find(o.viewpoint());
  if (!vp) return absl::FailedPreconditionError(absl::StrCat("viewpoint ", o.viewpoint(), " is not in scan ", o.scan()));
  return sim::NavState::Restore(scene, *vp, o.view_index() % sim::kHeadingSteps, o.view_index() / sim::kHeadingSteps,
                                o.steps(), o.stopped());
}

absl::StatusOr<GuideSituation> ObserveForGuide(const sim::World& world, SimulatorPort& caller, SimulatorPort& guide_view,
                                               const std::string& session) {
  absl::StatusOr<v1::Observation> obs = caller.Observe(session);
  if (!obs.ok()) return rpc::Annotate(obs.status(), "the caller's session: simulator");
  absl::StatusOr<v1::PlannerViewResponse> view = guide_view.PlannerView(session);
  if (!view.ok()) return rpc::Annotate(view.status(), "the guide's planner view: simulator");
  absl::StatusOr<sim::NavState> state = StateOf(world, *obs);
  if (!state.ok()) return state.status();
  GuideSituation out{*state, {}};
  for (const std::string& id : view->path()) {
    const std::optional<int> v = state->scene().Find(id);
    if (!v) return absl::InternalError(absl::StrCat("planner view viewpoint ", id, " is not in the scene"));
    out.path.push_back(*v);
  }
  return out;
}

}  // namespace navchat::engine
