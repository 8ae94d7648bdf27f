#include "clients/game.h"

#include <algorithm>
#include <future>
#include <limits>
#include <mutex>
#include <thread>

#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "server/grpc_status.h"

namespace navchat::clients {
namespace {

struct Defaults {
  int ask_every = 4, max_exchanges = 20, max_actions = 80, horizon_actions = 5;
  double temperature = 0.6;
};

}  // namespace

absl::StatusOr<v1::GameOptions> NormalizeGameOptions(const v1::GameOptions& in) {
  const Defaults d;
  v1::GameOptions o = in;
  if (o.branches() == 0) o.set_branches(1);
  if (o.ask_every() == 0) o.set_ask_every(d.ask_every);
  if (o.max_exchanges() == 0) o.set_max_exchanges(d.max_exchanges);
  if (o.max_actions() == 0) o.set_max_actions(d.max_actions);
  if (o.horizon_actions() == 0) o.set_horizon_actions(d.horizon_actions);
  if (o.temperature() == 0) o.set_temperature(d.temperature);
  if (o.rule() == v1::BRANCH_RULE_UNSPECIFIED) o.set_rule(v1::BRANCH_RULE_CONFIDENCE);
  auto range = [](absl::string_view field, int v, int lo, int hi) -> absl::Status {
    if (v < lo || v > hi) return absl::InvalidArgumentError(absl::StrCat("options.", field, ": ", v, ", expected ", lo, "..", hi));
    return absl::OkStatus();
  };
  for (absl::Status st : {range("branches", o.branches(), 1, 4), range("ask_every", o.ask_every(), 1, 80),
                          range("max_exchanges", o.max_exchanges(), 0, 40), range("max_actions", o.max_actions(), 1, 80),
                          range("horizon_actions", o.horizon_actions(), 1, 80), range("budget", o.budget(), 0, 1 << 20)}) {
    if (!st.ok()) return st;
  }
  if (o.temperature() < 0 || o.temperature() > 10) {
    return absl::InvalidArgumentError(absl::StrCat("options.temperature: ", o.temperature(), ", expected 0..10"));
  }
  if (!v1::BranchRule_IsValid(o.rule()) || !v1::Horizon_IsValid(o.horizon()) || !v1::HistoryCondition_IsValid(o.history())) {
    return absl::InvalidArgumentError("options: rule, horizon or history is not one of its values");
  }
  return o;
}

GameRunner::GameRunner(GameEndpoints endpoints, RetryPolicy retry)
    : endpoints_(std::move(endpoints)), retry_(retry), sim_(v1::Simulator::NewStub(endpoints_.simulator)),
      navigator_(v1::Navigator::NewStub(endpoints_.navigator)), guide_(v1::Guide::NewStub(endpoints_.guide)) {}

namespace {

enum class Service { kSimulator, kNavigator, kGuide };

// One call, retried with backoff while UNAVAILABLE; errors name the service and method.
template <typename Response, typename Invoke>
absl::StatusOr<Response> Call(const RetryPolicy& retry, GameRunner::Usage& usage, Service service, absl::string_view what,
                              const std::string& token, Invoke invoke) {
  const absl::Time give_up = absl::Now() + retry.give_up_after;
  absl::Duration backoff = retry.first_backoff;
  while (true) {
    grpc::ClientContext context;
    context.AddMetadata("authorization", "Bearer " + token);
    context.set_deadline(std::chrono::system_clock::now() + absl::ToChronoMilliseconds(retry.call_deadline));
    Response response;
    const absl::Time start = absl::Now();
    const grpc::Status status = invoke(&context, &response);
    const int64_t us = absl::ToInt64Microseconds(absl::Now() - start);
    switch (service) {
      case Service::kSimulator: usage.simulator_calls++; usage.simulator_us += us; break;
      case Service::kNavigator:
        usage.navigator_calls++;
        usage.navigator_us += us;
        if (absl::EndsWith(what, " Ask")) usage.ask_calls++, usage.ask_us += us;
        break;
      case Service::kGuide: usage.guide_calls++; usage.guide_us += us; break;
    }
    if (status.ok()) return response;
    if (status.error_code() != grpc::StatusCode::UNAVAILABLE || absl::Now() + backoff > give_up) {
      return absl::Status(static_cast<absl::StatusCode>(status.error_code()),
                          absl::StrCat(what, ": ", status.error_message()));
    }
    absl::SleepFor(backoff);
    backoff = std::min(backoff * 2, retry.max_backoff);
  }
}

constexpr double kTie = 1e-5;

double Mean(const google::protobuf::RepeatedField<double>& xs) {
  if (xs.empty()) return -std::numeric_limits<double>::infinity();
  double s = 0;
  for (double x : xs) s += x;
  return s / xs.size();
}

}  // namespace

class GameRunner::Game {
 public:
  Game(GameRunner* runner, const v1::Episode& episode, v1::GameOptions options, std::string score_token)
      : r_(runner), episode_(episode), o_(std::move(options)), score_token_(std::move(score_token)) {}

  absl::StatusOr<v1::GameRecord> Run() {
    record_.set_episode_id(episode_.episode_id());
    record_.set_scan(episode_.scan());
    record_.set_target(episode_.target());
    *record_.mutable_options() = o_;
    v1::StartSessionRequest start;
    start.set_episode_id(episode_.episode_id());
    start.set_guide(r_->endpoints_.guide_name);
    auto started = Sim<v1::StartSessionResponse>("StartSession", [&](auto* c, auto* out) { return r_->sim_->StartSession(c, start, out); });
    if (!started.ok()) return started.status();
    session_ = started->observation().session_id();
    *record_.add_trajectory() = started->observation();
    absl::Status st = Loop();
    if (st.ok()) st = Finish();
    CloseQuietly({session_});
    if (!st.ok()) return st;
    record_.set_calls(calls_.load());
    return record_;
  }

 private:
  template <typename Response, typename Invoke>
  absl::StatusOr<Response> Sim(absl::string_view rpc, Invoke invoke, const std::string* token = nullptr) {
    ++calls_;
    return Call<Response>(r_->retry_, r_->usage_, Service::kSimulator, absl::StrCat("simulator ", rpc),
                          token ? *token : r_->endpoints_.navigator_token, invoke);
  }
  template <typename Response, typename Invoke>
  absl::StatusOr<Response> Navigator(absl::string_view rpc, Invoke invoke) {
    ++calls_;
    return Call<Response>(r_->retry_, r_->usage_, Service::kNavigator, absl::StrCat("navigator ", rpc),
                          r_->endpoints_.navigator_token, invoke);
  }
  template <typename Response, typename Invoke>
  absl::StatusOr<Response> Guide(absl::string_view rpc, Invoke invoke) {
    ++calls_;
    return Call<Response>(r_->retry_, r_->usage_, Service::kGuide, absl::StrCat("guide ", rpc),
                          r_->endpoints_.navigator_token, invoke);
  }

  bool Affordable(int calls) const { return o_.budget() == 0 || calls_.load() + calls <= o_.budget(); }

  absl::Status Loop() {
    int since_question = o_.ask_every();  // the first question comes before the first action
    int exchanges = 0;
    record_.set_end_reason("max_actions");
    while (!stopped_ && actions_ < o_.max_actions()) {
      const bool ask = since_question >= o_.ask_every() && exchanges < o_.max_exchanges();
      if (ask) {
        const int n = o_.branches();
        const int branch_cost = 1 + n + 1 + n * n * (o_.rule() == v1::BRANCH_RULE_PROGRESS ? 2 : 1) + 1;
        if (n > 1 && Affordable(branch_cost + 1)) {
          absl::StatusOr<int> taken = Branch(exchanges);
          if (!taken.ok()) return taken.status();
          since_question = *taken;
        } else {
          if (!Affordable(3)) {
            record_.set_end_reason("budget");
            return absl::OkStatus();
          }
          absl::StatusOr<std::vector<v1::Utterance>> q = Ask(1, exchanges);
          if (!q.ok()) return q.status();
          absl::StatusOr<std::vector<v1::Utterance>> a = Answer((*q)[0].text(), 1, exchanges);
          if (!a.ok()) return a.status();
          AddExchange((*q)[0].text(), (*a)[0].text());
          since_question = 0;
        }
        ++exchanges;
        continue;
      }
      if (!Affordable(1)) {
        record_.set_end_reason("budget");
        return absl::OkStatus();
      }
      int k = o_.max_actions() - actions_;
      if (exchanges < o_.max_exchanges()) k = std::min(k, o_.ask_every() - since_question);
      absl::StatusOr<v1::RolloutResponse> out = Rollout(session_, Dialogue(), state_, k, exchanges);
      if (!out.ok()) return out.status();
      Adopt(*out);
      since_question += out->actions_size();
    }
    if (stopped_) record_.set_end_reason("stopped");
    return absl::OkStatus();
  }

  // RMM at one question: N questions, N answers each, N*N forked branches rolled out in parallel; the
  // rule's best one is adopted. Returns the actions the branch took.
  absl::StatusOr<int> Branch(int exchange) {
    const int n = o_.branches();
    absl::StatusOr<std::vector<v1::Utterance>> questions = Ask(n, exchange);
    if (!questions.ok()) return questions.status();
    std::vector<std::future<absl::StatusOr<std::vector<v1::Utterance>>>> answer_calls;
    for (const v1::Utterance& q : *questions) {
      answer_calls.push_back(std::async(std::launch::async, [&, text = q.text()] { return Answer(text, n, exchange); }));
    }
    std::vector<std::pair<std::string, std::string>> qa;
    absl::Status failed;
    for (size_t i = 0; i < answer_calls.size(); ++i) {
      absl::StatusOr<std::vector<v1::Utterance>> answers = answer_calls[i].get();
      if (!answers.ok()) {
        failed = answers.status();
        continue;
      }
      for (const v1::Utterance& a : *answers) qa.emplace_back((*questions)[i].text(), a.text());
    }
    if (!failed.ok()) return failed;
    v1::ForkRequest fork;
    fork.set_session_id(session_);
    fork.set_count(static_cast<int>(qa.size()));
    auto forks = Sim<v1::ForkResponse>("Fork", [&](auto* c, auto* out) { return r_->sim_->Fork(c, fork, out); });
    if (!forks.ok()) return forks.status();
    std::vector<std::string> ids;
    for (const v1::Observation& o : forks->observations()) ids.push_back(o.session_id());
    int horizon = o_.horizon_actions();
    if (o_.horizon() == v1::HORIZON_NEXT_QUESTION) horizon = o_.ask_every();
    if (o_.horizon() == v1::HORIZON_END) horizon = o_.max_actions();
    horizon = std::min(horizon, o_.max_actions() - actions_);

    std::mutex mu;
    int in_flight = 0, most = 0;
    std::vector<std::future<absl::StatusOr<std::pair<v1::RolloutResponse, double>>>> rollouts;
    for (size_t b = 0; b < qa.size(); ++b) {
      rollouts.push_back(std::async(std::launch::async, [&, b]() -> absl::StatusOr<std::pair<v1::RolloutResponse, double>> {
        {
          std::lock_guard<std::mutex> lock(mu);
          most = std::max(most, ++in_flight);
        }
        std::vector<v1::DialogTurn> dialogue = Dialogue();
        dialogue.push_back(Turn("navigator", qa[b].first));
        dialogue.push_back(Turn("guide", qa[b].second));
        absl::StatusOr<v1::RolloutResponse> out = Rollout(ids[b], dialogue, state_, horizon, exchange);
        {
          std::lock_guard<std::mutex> lock(mu);
          --in_flight;
        }
        if (!out.ok()) return out.status();
        double value = Mean(out->log_probs());
        if (o_.rule() == v1::BRANCH_RULE_PROGRESS) {
          v1::ScoreRequest score;
          score.set_session_id(ids[b]);
          auto s = Sim<v1::ScoreResponse>("Score", [&](auto* c, auto* o) { return r_->sim_->Score(c, score, o); }, &score_token_);
          if (!s.ok()) return s.status();
          value = s->score().goal_progress();
        }
        return std::make_pair(*std::move(out), value);
      }));
    }
    v1::BranchChoice* choice = record_.add_branch_choices();
    choice->set_exchange(exchange);
    std::vector<v1::RolloutResponse> outs;
    int best = -1;
    for (size_t b = 0; b < rollouts.size(); ++b) {
      auto result = rollouts[b].get();
      if (!result.ok()) {
        failed = result.status();
        outs.emplace_back();
        continue;
      }
      v1::Branch* branch = choice->add_branches();
      branch->set_question(qa[b].first);
      branch->set_answer(qa[b].second);
      branch->mutable_actions()->CopyFrom(result->first.actions());
      branch->mutable_log_probs()->CopyFrom(result->first.log_probs());
      branch->set_value(result->second);
      // Values within kTie of each other are a tie, which the lowest index wins: batched decoder steps
      // round in the last float bits, and a replay must pick the same branch.
      if (best < 0 || result->second > choice->branches(best).value() + kTie) best = static_cast<int>(b);
      outs.push_back(std::move(result->first));
    }
    choice->set_concurrent(most);
    if (!failed.ok()) {
      ids.push_back(session_);
      CloseQuietly(ids);
      session_.clear();
      return failed;
    }
    choice->set_chosen(best);
    // Close the losers and the session the branches were forked from; the winner carries on.
    std::vector<std::string> losers = {session_};
    for (size_t b = 0; b < ids.size(); ++b) {
      if (static_cast<int>(b) != best) losers.push_back(ids[b]);
    }
    CloseQuietly(losers);
    session_ = ids[best];
    AddExchange(qa[best].first, qa[best].second);
    Adopt(outs[best]);
    return outs[best].actions_size();
  }

  absl::StatusOr<std::vector<v1::Utterance>> Ask(int n, int exchange) {
    v1::AskRequest req;
    req.set_session_id(session_);
    req.set_target(episode_.target());
    req.set_turn(exchange);
    req.set_n(n);
    req.set_temperature(o_.temperature());
    req.set_seed(o_.seed() * 1000003 + exchange);
    auto out = Navigator<v1::AskResponse>("Ask", [&](auto* c, auto* o) { return r_->navigator_->Ask(c, req, o); });
    if (!out.ok()) return out.status();
    if (out->questions().empty()) return absl::InternalError("navigator Ask: no question");
    return std::vector<v1::Utterance>(out->questions().begin(), out->questions().end());
  }

  absl::StatusOr<std::vector<v1::Utterance>> Answer(const std::string& question, int n, int exchange) {
    v1::AnswerRequest req;
    req.set_session_id(session_);
    req.set_target(episode_.target());
    req.set_question(question.empty() ? "?" : question);
    req.set_n(n);
    req.set_temperature(o_.temperature());
    req.set_seed(o_.seed() * 1000003 + exchange);
    auto out = Guide<v1::AnswerResponse>("Answer", [&](auto* c, auto* o) { return r_->guide_->Answer(c, req, o); });
    if (!out.ok()) return out.status();
    if (out->answers().empty()) return absl::InternalError("guide Answer: no answer");
    return std::vector<v1::Utterance>(out->answers().begin(), out->answers().end());
  }

  absl::StatusOr<v1::RolloutResponse> Rollout(const std::string& session, std::vector<v1::DialogTurn> dialogue,
                                              const std::string& state, int k, int exchange) {
    v1::RolloutRequest req;
    req.set_session_id(session);
    req.set_target(episode_.target());
    for (v1::DialogTurn& t : dialogue) *req.add_dialogue() = std::move(t);
    req.set_history(o_.history());
    req.set_state(state);
    req.set_max_actions(k);
    req.set_seed(o_.seed() * 1000003 + exchange);
    return Navigator<v1::RolloutResponse>("Rollout", [&](auto* c, auto* o) { return r_->navigator_->Rollout(c, req, o); });
  }

  static v1::DialogTurn Turn(const std::string& speaker, const std::string& text) {
    v1::DialogTurn t;
    t.set_speaker(speaker);
    t.set_message(text);
    return t;
  }
  std::vector<v1::DialogTurn> Dialogue() const { return dialogue_; }
  void AddExchange(const std::string& q, const std::string& a) {
    dialogue_.push_back(Turn("navigator", q));
    dialogue_.push_back(Turn("guide", a));
    v1::Exchange* e = record_.add_exchanges();
    e->set_nav_idx(actions_);
    e->set_question(q);
    e->set_answer(a);
    for (v1::DialogTurn* t : {&dialogue_[dialogue_.size() - 2], &dialogue_.back()}) t->set_nav_idx(actions_);
  }
  void Adopt(const v1::RolloutResponse& out) {
    for (int i = 0; i < out.actions_size(); ++i) {
      record_.add_actions(out.actions(i));
      *record_.add_trajectory() = out.observations(i);
    }
    actions_ += out.actions_size();
    state_ = out.state();
    stopped_ = out.stopped();
  }

  absl::Status Finish() {
    v1::ScoreRequest score;
    score.set_session_id(session_);
    auto s = Sim<v1::ScoreResponse>("Score", [&](auto* c, auto* o) { return r_->sim_->Score(c, score, o); }, &score_token_);
    if (s.ok()) {
      *record_.mutable_score() = s->score();
    } else if (s.status().code() == absl::StatusCode::kPermissionDenied ||
               s.status().code() == absl::StatusCode::kUnauthenticated) {
      record_.set_score_error(std::string(s.status().message()));
    } else {
      return s.status();
    }
    return absl::OkStatus();
  }

  void CloseQuietly(std::vector<std::string> ids) {
    ids.erase(std::remove(ids.begin(), ids.end(), std::string()), ids.end());
    if (ids.empty()) return;
    v1::CloseRequest req;
    for (const std::string& id : ids) req.add_session_ids(id);
    (void)Sim<v1::CloseResponse>("Close", [&](auto* c, auto* o) { return r_->sim_->Close(c, req, o); });
  }

  GameRunner* r_;
  const v1::Episode& episode_;
  const v1::GameOptions o_;
  const std::string score_token_;
  v1::GameRecord record_;
  std::string session_, state_;
  std::vector<v1::DialogTurn> dialogue_;
  int actions_ = 0;
  bool stopped_ = false;
  std::atomic<int> calls_{0};
};

absl::StatusOr<v1::GameRecord> GameRunner::Play(const v1::Episode& episode, const v1::GameOptions& options,
                                                const std::string& score_token) {
  absl::StatusOr<v1::GameOptions> o = NormalizeGameOptions(options);
  if (!o.ok()) return o.status();
  Game game(this, episode, *o, score_token);
  absl::StatusOr<v1::GameRecord> record = game.Run();
  if (record.ok()) {
    std::lock_guard<std::mutex> lock(info_mu_);
    if (!info_) {
      absl::StatusOr<v1::CoordinatorInfo> info = Describe();
      if (info.ok()) info_ = *info;
    }
    if (info_) *record->mutable_agents() = *info_;
  }
  return record;
}

absl::StatusOr<v1::CoordinatorInfo> GameRunner::Describe() {
  v1::CoordinatorInfo info;
  v1::DescribeRequest req;
  auto nav = Call<v1::AgentInfo>(retry_, usage_, Service::kNavigator, "navigator Describe", endpoints_.navigator_token,
                                 [&](auto* c, auto* o) { return navigator_->Describe(c, req, o); });
  if (!nav.ok()) return nav.status();
  auto guide = Call<v1::AgentInfo>(retry_, usage_, Service::kGuide, "guide Describe", endpoints_.navigator_token,
                                   [&](auto* c, auto* o) { return guide_->Describe(c, req, o); });
  if (!guide.ok()) return guide.status();
  *info.mutable_navigator() = *nav;
  *info.mutable_guide() = *guide;
  return info;
}

}  // namespace navchat::clients
