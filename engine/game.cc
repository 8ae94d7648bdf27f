#include "engine/game.h"

#include <algorithm>
#include <cmath>
#include <future>
#include <limits>
#include <mutex>
#include <numeric>
#include <stdexcept>

#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "rpc/status.h"
#include "absl/time/clock.h"
#include "engine/convert.h"
#include "engine/options.h"
#include "simulator/splitmix.h"

namespace navchat::engine {
namespace {

constexpr double kTie = 1e-5;

// A navigator's answer the engine can use: one observation and log-probability per action, valid
// actions, no more than asked for.
absl::Status CheckRollout(const RolloutResult& r, int asked, bool may_ask = false) {
  if (r.actions.size() != r.observations.size() || r.actions.size() != r.log_probs.size()) {
    return absl::InternalError(absl::StrCat("navigator Rollout: ", r.actions.size(), " actions, ", r.observations.size(),
                                            " observations, ", r.log_probs.size(), " log-probabilities"));
  }
  if (static_cast<int>(r.actions.size()) > asked) {
    return absl::InternalError(absl::StrCat("navigator Rollout: ", r.actions.size(), " actions, asked for at most ", asked));
  }
  if (r.actions.empty() && !r.stopped && !(r.ask && may_ask) && r.abandoned.empty()) {
    return absl::InternalError(r.ask ? "navigator Rollout: no action, and asks with no question left"
                                     : "navigator Rollout: no action and no stop");
  }
  for (v1::Action a : r.actions) {
    if (a == v1::ACTION_UNSPECIFIED || !v1::Action_IsValid(a)) {
      return absl::InternalError(absl::StrCat("navigator Rollout: action ", static_cast<int>(a), " is not an action"));
    }
  }
  // Entropies (nats) decide where a game branches: one an action or none, each a number >= 0.
  if (!r.entropies.empty() && r.entropies.size() != r.actions.size()) {
    return absl::InternalError(absl::StrCat("navigator Rollout: ", r.entropies.size(), " entropies for ", r.actions.size(), " actions"));
  }
  std::vector<double> entropies = r.entropies;
  if (r.next_entropy) entropies.push_back(*r.next_entropy);
  for (double h : entropies) {
    if (!(h >= 0) || !std::isfinite(h)) return absl::InternalError(absl::StrCat("navigator Rollout: entropy ", h, " is not one"));
  }
  return absl::OkStatus();
}


// A branch's confidence from its actions' log-probabilities. `horizon`: the actions it was asked for; a
// rollout that stopped before them is, under the horizon rule, scored as if its stop were chosen again
// at each action it did not take (otherwise one stop outscores five confident moves by being short).
double Value(v1::BranchRule rule, const std::vector<double>& log_probs, bool stopped, int horizon) {
  if (log_probs.empty()) return -std::numeric_limits<double>::infinity();
  const double sum = std::accumulate(log_probs.begin(), log_probs.end(), 0.0);
  const int taken = static_cast<int>(log_probs.size());
  switch (rule) {
    case v1::BRANCH_RULE_MEAN_CONFIDENCE: return sum / taken;
    case v1::BRANCH_RULE_HORIZON_CONFIDENCE:
      return stopped && horizon > taken ? sum + (horizon - taken) * log_probs.back() : sum;
    default: return sum;
  }
}

}  // namespace

uint64_t MixSeed(uint64_t seed, std::initializer_list<uint64_t> parts) {
  // splitmix64 over the parts, so nearby coordinates give unrelated seeds.
  const auto mix = sim::SplitMix;
  uint64_t x = mix(seed);
  for (uint64_t p : parts) x = mix(x ^ mix(p + 1));
  return x;
}

GameEngine::GameEngine(GamePorts ports, Executor* executor) : ports_(std::move(ports)), executor_(executor) {}

class GameEngine::Game {
 public:
  Game(const GameEngine* engine, const v1::Episode& episode, v1::GameOptions options, SimulatorPort* scorer)
      : e_(engine), episode_(episode), o_(std::move(options)), scorer_(scorer) {}

  absl::StatusOr<v1::GameRecord> Run() {
    record_.set_episode_id(episode_.episode_id());
    record_.set_scan(episode_.scan());
    record_.set_target(episode_.target());
    *record_.mutable_options() = o_;
    // NDH: the instance's human dialogue is the game's, fixed; no question is asked, so no guide may
    // read the session's planner view.
    const bool ndh = o_.task() == v1::TASK_NDH;
    if (ndh) {
      absl::StatusOr<std::vector<Turn>> turns = ParseTurns(episode_.history());
      if (!turns.ok()) {
        return absl::InvalidArgumentError(absl::StrCat("episode ", episode_.episode_id(), ": history: ", turns.status().message()));
      }
      dialogue_ = *std::move(turns);
      for (Turn& t : dialogue_) t.nav_idx = 0;  // said before the start
    }
    const std::string guide = ndh ? "" : e_->ports_.guide_name;
    absl::StatusOr<v1::Observation> started =
        Sim("StartSession", [&] { return e_->ports_.simulator->Start(episode_.episode_id(), guide, o_.run_id()); });
    if (!started.ok()) return started.status();
    session_ = started->session_id();
    *record_.add_trajectory() = *started;
    record_.mutable_trajectory()->rbegin()->clear_state();  // the record keeps no signed states
    absl::Status st = Loop();
    if (!st.ok() && st.code() == absl::StatusCode::kAborted && Abandoned()) {
      // A player left: the game so far is the record, scored as it stands.
      record_.set_end_reason("abandoned");
      record_.set_abandoned(std::string(st.message()));
      st = absl::OkStatus();
    }
    if (st.ok()) st = Finish();
    CloseQuietly({session_});
    if (!st.ok()) return st;
    record_.set_calls(calls_.load());
    return record_;
  }

 private:
  // One port call, counted and timed; errors name the port and method.
  template <typename F>
  auto Count(absl::string_view what, std::atomic<int64_t>& calls, std::atomic<int64_t>& us, F f) -> decltype(f()) {
    ++calls_;
    const absl::Time start = absl::Now();
    // A port that throws fails its call, never the engine (tasks of the executor must not throw).
    decltype(f()) result = absl::InternalError("no result");
    try {
      result = f();
    } catch (const std::exception& e) {
      result = absl::InternalError(absl::StrCat("threw: ", e.what()));
    } catch (...) {
      result = absl::InternalError("threw");
    }
    calls++;
    us += absl::ToInt64Microseconds(absl::Now() - start);
    if (!absl::StartsWith(what, "simulator") && StatusOf(result).code() == absl::StatusCode::kAborted) {
      abandoned_ = true;
    }
    if constexpr (std::is_same_v<decltype(result), absl::Status>) {
      return rpc::Annotate(result, what);
    } else {
      if (!result.ok()) return decltype(result)(rpc::Annotate(result.status(), what));
      return result;
    }
  }
  static absl::Status StatusOf(const absl::Status& s) { return s; }
  template <typename T>
  static absl::Status StatusOf(const absl::StatusOr<T>& s) { return s.status(); }
  bool Abandoned() const { return abandoned_.load(); }

  template <typename F>
  auto Sim(absl::string_view rpc, F f) -> decltype(f()) {
    Usage& u = e_->usage_;
    return Count(absl::StrCat("simulator ", rpc), u.simulator_calls, u.simulator_us, f);
  }
  template <typename F>
  auto Nav(absl::string_view rpc, F f) -> decltype(f()) {
    Usage& u = e_->usage_;
    return Count(absl::StrCat("navigator ", rpc), u.navigator_calls, u.navigator_us, f);
  }

  // Whether `calls` more fit the budget with the final Score and Close still to come.
  bool Affordable(int calls) const { return o_.budget() == 0 || calls_.load() + calls + 2 <= o_.budget(); }

  absl::Status Loop() {
    int since_question = o_.ask_every();  // the first question comes before the first action
    int exchanges = 0;
    record_.set_end_reason("max_actions");
    while (!stopped_ && actions_ < o_.max_actions()) {
      if (since_question >= o_.ask_every() && exchanges < o_.max_exchanges()) {
        const int n = o_.branches(), r = o_.rollouts();
        const bool rmm = n > 1 || r > 1;
        const int branches = n * n * r;
        const int rmm_cost = 1 + n + 1 + branches * (o_.rule() == v1::BRANCH_RULE_PROGRESS ? 2 : 1) + 1 + o_.ask_every();
        // --branch-entropy: branch only where the navigator is unsure of its next action (or we do not know).
        const bool unsure = o_.branch_entropy() <= 0 || !entropy_ || *entropy_ >= o_.branch_entropy();
        if (rmm && unsure && Affordable(rmm_cost)) {
          absl::StatusOr<int> taken = Branch(exchanges);
          if (!taken.ok()) return taken.status();
          since_question = *taken;
        } else {
          if (!Affordable(2)) {
            record_.set_end_reason("budget");
            return absl::OkStatus();
          }
          absl::StatusOr<std::vector<Utterance>> q = Ask(1, exchanges);
          if (!q.ok()) return q.status();
          absl::StatusOr<std::vector<Utterance>> a = Answer((*q)[0].text, 1, exchanges, 0);
          if (!a.ok()) return a.status();
          AddExchange((*q)[0].text, (*a)[0].text);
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
      RolloutRequest req = Request(session_, dialogue_, k, exchanges);
      absl::StatusOr<RolloutResult> out = Nav("Rollout", [&] { return e_->ports_.navigator->Rollout(req); });
      if (!out.ok()) return out.status();
      record_.set_rollouts(record_.rollouts() + 1);
      LearnState(session_, *out);
      const bool may_ask = exchanges < o_.max_exchanges();
      if (absl::Status st = CheckRollout(*out, k, may_ask); !st.ok()) return st;
      Adopt(*out, static_cast<int>(out->actions.size()));
      if (!out->abandoned.empty()) {
        abandoned_ = true;
        return rpc::Annotate(absl::AbortedError(out->abandoned), "navigator Rollout");
      }
      state_ = out->state;
      entropy_ = EntropyAfter(*out, static_cast<int>(out->actions.size()));
      since_question += static_cast<int>(out->actions.size());
      if (out->ask && may_ask && !stopped_) since_question = o_.ask_every();
    }
    if (stopped_) record_.set_end_reason("stopped");
    return absl::OkStatus();
  }

  RolloutRequest Request(const std::string& session, std::vector<Turn> dialogue, int k, int exchange) const {
    RolloutRequest req;
    req.session = session;
    req.session_state = e_->ports_.simulator->StateOf(session);
    req.target = episode_.target();
    req.dialogue = std::move(dialogue);
    req.history = o_.history();
    req.state = state_;
    req.max_actions = k;
    req.seed = MixSeed(o_.seed(), {3, static_cast<uint64_t>(exchange), static_cast<uint64_t>(actions_)});
    req.questions_left = std::max(0, o_.max_exchanges() - exchange);
    req.next_entropy = o_.branch_entropy() > 0 && (o_.branches() > 1 || o_.rollouts() > 1);
    return req;
  }

  struct BranchResult {
    RolloutResult out;
    double value = 0;
  };

  // RMM at one question; returns how many of the chosen branch's actions the game went on with.
  absl::StatusOr<int> Branch(int exchange) {
    const int n = o_.branches(), r = o_.rollouts();
    absl::StatusOr<std::vector<Utterance>> questions = Ask(n, exchange);
    if (!questions.ok()) return questions.status();
    if (static_cast<int>(questions->size()) != n) {
      return absl::InternalError(absl::StrCat("navigator Ask: ", questions->size(), " questions, asked for ", n));
    }
    std::vector<std::future<absl::StatusOr<std::vector<Utterance>>>> answer_calls;
    for (int i = 0; i < n; ++i) {
      answer_calls.push_back(e_->executor_->Submit(
          [this, text = (*questions)[i].text, n, exchange, i] { return Answer(text, n, exchange, i); }));
    }
    struct Pair {
      int q, a;
      std::string question, answer;
    };
    std::vector<Pair> pairs;
    absl::Status failed;
    for (int i = 0; i < n; ++i) {
      absl::StatusOr<std::vector<Utterance>> answers = answer_calls[i].get();
      if (!answers.ok()) {
        failed = answers.status();
        continue;
      }
      if (static_cast<int>(answers->size()) != n) {
        failed = absl::InternalError(absl::StrCat("guide Answer: ", answers->size(), " answers, asked for ", n));
        continue;
      }
      for (int j = 0; j < n; ++j) pairs.push_back({i, j, (*questions)[i].text, (*answers)[j].text});
    }
    if (!failed.ok()) return failed;

    const int count = n * n * r;
    absl::StatusOr<std::vector<v1::Observation>> forks =
        Sim("Fork", [&] { return e_->ports_.simulator->Fork(session_, count); });
    if (!forks.ok()) return forks.status();
    std::vector<std::string> ids;
    for (const v1::Observation& o : *forks) ids.push_back(o.session_id());
    if (static_cast<int>(ids.size()) != count) {
      CloseQuietly(ids);
      return absl::InternalError(absl::StrCat("simulator Fork: ", ids.size(), " copies, asked for ", count));
    }
    int horizon = o_.horizon_actions();
    if (o_.horizon() == v1::HORIZON_NEXT_QUESTION) horizon = o_.ask_every();
    if (o_.horizon() == v1::HORIZON_END) horizon = o_.max_actions();
    horizon = std::min(horizon, o_.max_actions() - actions_);
    // After the last question there is no spacing to keep: the whole horizon is adopted.
    const bool last = exchange + 1 >= o_.max_exchanges();
    const int keep = last ? horizon : std::min(o_.ask_every(), horizon);

    std::vector<RolloutRequest> requests;
    for (int b = 0; b < count; ++b) {
      const Pair& p = pairs[b / r];
      const int rollout = b % r;
      RolloutRequest req = Request(ids[b], dialogue_, horizon, exchange);
      req.dialogue.push_back({Speaker::kNavigator, p.question, actions_});
      req.dialogue.push_back({Speaker::kGuide, p.answer, actions_});
      req.sample = rollout > 0;
      req.seed = MixSeed(o_.seed(), {4, static_cast<uint64_t>(exchange), static_cast<uint64_t>(p.q),
                                     static_cast<uint64_t>(p.a), static_cast<uint64_t>(rollout)});
      req.keep_state_after = keep < horizon ? keep : 0;
      requests.push_back(std::move(req));
    }
    // A rollout's result checked and valued (the progress rule asks the scorer).
    auto finish = [this](const RolloutRequest& req, absl::StatusOr<RolloutResult> out) -> absl::StatusOr<BranchResult> {
      if (!out.ok()) return out.status();
      const std::string& id = req.session;
      LearnState(id, *out);
      if (absl::Status st = CheckRollout(*out, req.max_actions); !st.ok()) return st;
      if (req.keep_state_after > 0 && static_cast<int>(out->actions.size()) > req.keep_state_after &&
          out->kept_state.empty()) {
        return absl::InternalError("navigator Rollout: no kept_state after the asked actions");
      }
      BranchResult result{*std::move(out), 0};
      if (o_.rule() == v1::BRANCH_RULE_PROGRESS) {
        if (scorer_ == nullptr) return absl::FailedPreconditionError("the progress rule needs an evaluator's scores");
        scorer_->Remember(id, e_->ports_.simulator->StateOf(id));
        absl::StatusOr<v1::Score> s = Sim("Score", [&] { return scorer_->Score(id); });
        if (!s.ok()) return s.status();
        result.value = s->goal_progress();
      } else {
        result.value = Value(o_.rule(), result.out.log_probs, result.out.stopped, req.max_actions);
      }
      return result;
    };
    std::vector<absl::StatusOr<BranchResult>> results;
    int most = 0;
    record_.set_rollouts(record_.rollouts() + count);
    // All of the step's rollouts in one call where the navigator takes them (it batches their
    // encodings and decoder steps), else each on the executor as its own Rollout. A batch counts as
    // its rollouts in the game's calls, so budgets and records do not depend on which way it went.
    if (!e_->rollout_batch_unimplemented_.load()) {
      // On the executor, so that its bound holds: a batch is one call in flight there.
      absl::StatusOr<std::vector<RolloutResult>> batch =
          e_->executor_
              ->Submit([&] { return Nav("RolloutBatch", [&] { return e_->ports_.navigator->RolloutBatch(requests); }); })
              .get();
      if (batch.status().code() == absl::StatusCode::kUnimplemented) {
        e_->rollout_batch_unimplemented_ = true;
        --calls_;  // not the game's: its rollouts go one by one instead
      } else if (!batch.ok()) {
        ids.push_back(session_);
        CloseQuietly(ids);
        session_.clear();
        return batch.status();
      } else if (static_cast<int>(batch->size()) != count) {
        ids.push_back(session_);
        CloseQuietly(ids);
        session_.clear();
        return absl::InternalError(absl::StrCat("navigator RolloutBatch: ", batch->size(), " results for ", count, " rollouts"));
      } else {
        calls_ += count - 1;
        most = count;
        for (int b = 0; b < count; ++b) results.push_back(finish(requests[b], std::move((*batch)[b])));
      }
    }
    if (results.empty()) {
      std::mutex mu;
      int in_flight = 0;
      std::vector<std::future<absl::StatusOr<BranchResult>>> rollouts;
      for (int b = 0; b < count; ++b) {
        rollouts.push_back(e_->executor_->Submit([this, &req = requests[b], &mu, &in_flight, &most,
                                                  &finish]() -> absl::StatusOr<BranchResult> {
          {
            std::lock_guard<std::mutex> lock(mu);
            most = std::max(most, ++in_flight);
          }
          absl::StatusOr<RolloutResult> out = Nav("Rollout", [&] { return e_->ports_.navigator->Rollout(req); });
          {
            std::lock_guard<std::mutex> lock(mu);
            --in_flight;
          }
          return finish(req, std::move(out));
        }));
      }
      for (auto& f : rollouts) results.push_back(f.get());
    }
    v1::BranchChoice* choice = record_.add_branch_choices();
    choice->set_exchange(exchange);
    std::vector<RolloutResult> outs(count);
    std::vector<double> values(count, 0);
    int best = -1;
    for (int b = 0; b < count; ++b) {
      absl::StatusOr<BranchResult>& result = results[b];
      if (!result.ok()) {
        failed = result.status();
        continue;
      }
      const Pair& p = pairs[b / r];
      v1::Branch* branch = choice->add_branches();
      branch->set_question(p.question);
      branch->set_answer(p.answer);
      branch->set_question_index(p.q);
      branch->set_answer_index(p.a);
      branch->set_rollout_index(b % r);
      for (v1::Action a : result->out.actions) branch->add_actions(a);
      for (double lp : result->out.log_probs) branch->add_log_probs(lp);
      branch->set_value(result->value);
      // Values within kTie are a tie, which the lowest index wins: batched decoder steps round in the
      // last float bits, and a replay must pick the same branch.
      values[b] = result->value;
      if (best < 0 || result->value > values[best] + kTie) best = b;
      outs[b] = std::move(result->out);
    }
    choice->set_concurrent(most);
    if (!failed.ok()) {
      ids.push_back(session_);
      CloseQuietly(ids);
      session_.clear();
      return failed;
    }
    choice->set_chosen(best);
    const RolloutResult& won = outs[best];
    const Pair& p = pairs[best / r];
    AddExchange(p.question, p.answer);
    const int taken = static_cast<int>(won.actions.size());
    // In an evaluation run the game's own (root) session carries on, since only it can be scored on a
    // hidden split: the winner's actions are replayed on it. Otherwise the winner's fork carries on.
    if (taken <= keep && o_.run_id().empty()) {
      // The winner's fork carries on; the others and the session they were forked from close.
      std::vector<std::string> losers = {session_};
      for (int b = 0; b < count; ++b) {
        if (b != best) losers.push_back(ids[b]);
      }
      CloseQuietly(losers);
      session_ = ids[best];
      Adopt(won, taken);
      state_ = won.state;
      entropy_ = EntropyAfter(won, taken);
      choice->set_adopted_actions(taken);
      return taken;
    }
    // The winner looked further ahead than the game goes (or the game is in a run): its first `keep`
    // actions are replayed on the session it was forked from (moves are deterministic), with the state
    // it had there.
    CloseQuietly(ids);
    const int replay = std::min(keep, taken);
    const std::string& state_after = taken <= keep ? won.state : won.kept_state;
    RolloutResult replayed;
    replayed.state = state_after;
    for (int k = 0; k < replay; ++k) {
      absl::StatusOr<v1::Observation> o = Sim("Act", [&] { return e_->ports_.simulator->Act(session_, won.actions[k]); });
      if (!o.ok()) return o.status();
      if (o->viewpoint() != won.observations[k].viewpoint() || o->view_index() != won.observations[k].view_index()) {
        return absl::InternalError(absl::StrCat("simulator Act: replaying branch ", best, " action ", k,
                                                " reached another place than the branch did"));
      }
      replayed.actions.push_back(won.actions[k]);
      replayed.log_probs.push_back(won.log_probs[k]);
      replayed.observations.push_back(*std::move(o));
    }
    Adopt(replayed, replay);
    state_ = state_after;
    entropy_ = EntropyAfter(won, replay);
    choice->set_adopted_actions(replay);
    return replay;
  }

  absl::StatusOr<std::vector<Utterance>> Ask(int n, int exchange) {
    AskRequest req{session_, episode_.target(), exchange, n, o_.temperature(),
                   MixSeed(o_.seed(), {1, static_cast<uint64_t>(exchange)})};
    req.session_state = e_->ports_.simulator->StateOf(session_);
    Usage& u = e_->usage_;
    auto out = Nav("Ask", [&] {
      const absl::Time start = absl::Now();
      auto result = e_->ports_.navigator->Ask(req);
      ++u.ask_calls;
      u.ask_us += absl::ToInt64Microseconds(absl::Now() - start);
      return result;
    });
    if (out.ok() && out->empty()) return absl::InternalError("navigator Ask: no question");
    return out;
  }

  absl::StatusOr<std::vector<Utterance>> Answer(const std::string& question, int n, int exchange, int question_index) {
    AnswerRequest req{session_, episode_.target(), question.empty() ? "?" : question, n, o_.temperature(),
                      MixSeed(o_.seed(), {2, static_cast<uint64_t>(exchange), static_cast<uint64_t>(question_index)}),
                      dialogue_};
    req.session_state = e_->ports_.simulator->StateOf(session_);
    Usage& u = e_->usage_;
    auto out = Count("guide Answer", u.guide_calls, u.guide_us, [&] { return e_->ports_.guide->Answer(req); });
    if (out.ok() && out->empty()) return absl::InternalError("guide Answer: no answer");
    return out;
  }

  void AddExchange(const std::string& q, const std::string& a) {
    dialogue_.push_back({Speaker::kNavigator, q, actions_});
    dialogue_.push_back({Speaker::kGuide, a, actions_});
    v1::Exchange* e = record_.add_exchanges();
    e->set_nav_idx(actions_);
    e->set_question(q);
    e->set_answer(a);
    if (entropy_) e->set_entropy(*entropy_);
  }
  // The policy's entropy over its action after the first `k` of a rollout's (when it gave them).
  static std::optional<double> EntropyAfter(const RolloutResult& out, int k) {
    if (k < static_cast<int>(out.entropies.size())) return out.entropies[k];
    if (k == static_cast<int>(out.actions.size())) return out.next_entropy;
    return std::nullopt;
  }

  // A rollout acted on `session` elsewhere (the navigator's own simulator port): its state after it.
  void LearnState(const std::string& session, const RolloutResult& out) {
    if (!out.observations.empty()) e_->ports_.simulator->Remember(session, out.observations.back().state());
  }

  void Adopt(const RolloutResult& out, int k) {
    for (int i = 0; i < k; ++i) {
      record_.add_actions(out.actions[i]);
      *record_.add_trajectory() = out.observations[i];
      record_.mutable_trajectory()->rbegin()->clear_state();
    }
    actions_ += k;
    stopped_ = k > 0 ? out.observations[k - 1].stopped() : out.stopped;
  }

  absl::Status Finish() {
    if (scorer_ == nullptr) {
      record_.set_score_error("no scorer: scores come only through an evaluator's credential");
      return absl::OkStatus();
    }
    scorer_->Remember(session_, e_->ports_.simulator->StateOf(session_));
    absl::StatusOr<v1::Score> s = Sim("Score", [&] { return scorer_->Score(session_); });
    if (s.ok()) {
      *record_.mutable_score() = *s;
    } else if (s.status().code() == absl::StatusCode::kPermissionDenied ||
               s.status().code() == absl::StatusCode::kUnauthenticated ||
               s.status().code() == absl::StatusCode::kFailedPrecondition ||  // a hidden split's session not ended
               s.status().code() == absl::StatusCode::kAlreadyExists) {       // ... or its episode already scored
      record_.set_score_error(std::string(s.status().message()));
    } else {
      return s.status();
    }
    return absl::OkStatus();
  }

  void CloseQuietly(std::vector<std::string> ids) {
    ids.erase(std::remove(ids.begin(), ids.end(), std::string()), ids.end());
    if (ids.empty()) return;
    (void)Sim("Close", [&] { return e_->ports_.simulator->Close(ids); });
  }

  const GameEngine* e_;
  const v1::Episode& episode_;
  const v1::GameOptions o_;
  SimulatorPort* scorer_;
  v1::GameRecord record_;
  std::string session_, state_;
  std::vector<Turn> dialogue_;
  int actions_ = 0;
  bool stopped_ = false;
  std::optional<double> entropy_;  // the navigator's over its next action, where the last rollout gave it
  std::atomic<int> calls_{0};
  std::atomic<bool> abandoned_{false};  // a navigator or guide port answered ABORTED
};

absl::StatusOr<v1::GameRecord> GameEngine::Play(const v1::Episode& episode, const v1::GameOptions& options,
                                                SimulatorPort* scorer) const {
  absl::StatusOr<v1::GameOptions> o = NormalizeGameOptions(options);
  if (!o.ok()) return o.status();
  if (ports_.guide == nullptr && o->task() != v1::TASK_NDH) {
    return absl::FailedPreconditionError("no guide: only the NDH task (options.task) plays without one");
  }
  if (o->rule() == v1::BRANCH_RULE_PROGRESS && o->branches() * o->branches() * o->rollouts() > 1 && scorer == nullptr) {
    return absl::FailedPreconditionError("options.rule: progress needs an evaluator's scores (no scorer given)");
  }
  Game game(this, episode, *o, scorer);
  absl::StatusOr<v1::GameRecord> record = game.Run();
  if (!record.ok()) return record;
  absl::StatusOr<v1::CoordinatorInfo> info = Describe();
  if (info.ok()) *record->mutable_agents() = *info;
  return record;
}

absl::StatusOr<v1::CoordinatorInfo> GameEngine::Describe() const {
  {
    absl::MutexLock lock(&info_mu_);
    if (info_) return *info_;
  }
  // Asked without the lock held: two games may both ask once; the answers are the same.
  absl::StatusOr<v1::AgentInfo> nav = ports_.navigator->Describe();
  if (!nav.ok()) return rpc::Annotate(nav.status(), "navigator Describe");
  absl::StatusOr<v1::AgentInfo> guide = v1::AgentInfo();
  if (ports_.guide != nullptr) {
    guide = ports_.guide->Describe();
  } else {  // an NDH-only engine
    guide->set_kind("guide");
    guide->set_policy("none");
  }
  if (!guide.ok()) return rpc::Annotate(guide.status(), "guide Describe");
  v1::CoordinatorInfo info;
  *info.mutable_navigator() = *nav;
  *info.mutable_guide() = *guide;
  absl::MutexLock lock(&info_mu_);
  info_ = info;
  return info;
}

}  // namespace navchat::engine
