#include "agents/registry.h"

#include <algorithm>
#include <cstring>
#include <map>
#include <random>
#include <sstream>

#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "agents/history_cache.h"
#include "agents/learned_agents.h"
#include "agents/models.h"
#include "agents/speaker_batcher.h"
#include "agents/step_batcher.h"
#include "agents/teacher.h"
#include "agents/training.h"
#include "simulator/planner.h"
#include "simulator/scripted.h"

namespace navchat::agents {
namespace {

sim::Action NoBlindForward(const sim::NavState& state, sim::Action a) {
  return a == sim::Action::kForward && state.Navigable().empty() ? sim::Action::kRight : a;
}

class TeacherNavigator final : public NavigatorAgent {
 public:
  std::string name() const override { return "teacher"; }
  void Reset(const EpisodeContext& c) override { Update(c); }
  void Update(const EpisodeContext& c) override {
    if (c.goal != goal_) scene_ = nullptr;
    goal_ = c.goal;
  }
  NavStep Act(const sim::NavState& s) override {
    if (goal_.empty()) return {sim::Action::kStop};  // no oracle information: nothing to follow
    if (scene_ != &s.scene()) {
      scene_ = &s.scene();
      dist_ = sim::ForwardDistances(s.scene(), goal_);
    }
    return {TeacherAction(s, goal_, dist_)};
  }
  std::unique_ptr<NavigatorAgent> Clone() const override { return std::make_unique<TeacherNavigator>(); }
  std::string SaveState() const override { return "teacher"; }
  absl::Status LoadState(absl::string_view state) override {
    return state == "teacher" ? absl::OkStatus() : absl::InvalidArgumentError("state: not a teacher navigator's state");
  }
  bool oracle() const override { return true; }

 private:
  std::vector<int> goal_;
  const sim::Scene* scene_ = nullptr;
  std::vector<double> dist_;
};

// Uniform over the five moves, stopping with probability 1/20 a step. A game's draws are seeded from the
// agent's seed and where the game starts (house, viewpoint, heading, target), so every game has its
// own walk, the same whatever order or process plays it; a rollout that goes on from a saved state
// (LoadState) or is told a sampling seed goes on from that.
class RandomNavigator final : public NavigatorAgent {
 public:
  explicit RandomNavigator(uint64_t seed) : seed_(seed), rng_(seed) {}
  std::string name() const override { return "random"; }
  void Reset(const EpisodeContext& context) override {
    target_ = context.target;
    seeded_ = false;
  }
  void Update(const EpisodeContext&) override {}
  NavStep Act(const sim::NavState& s) override {
    if (!seeded_) {
      std::vector<uint32_t> key = {static_cast<uint32_t>(seed_), static_cast<uint32_t>(seed_ >> 32),
                                   static_cast<uint32_t>(s.viewpoint()), static_cast<uint32_t>(s.heading_step()),
                                   static_cast<uint32_t>(s.elevation_level())};
      const std::string* const texts[] = {&s.scene().scan(), &target_};
      for (const std::string* text : texts) {
        key.push_back(0xFFFFFFFFu);  // a separator no byte is
        key.insert(key.end(), text->begin(), text->end());
      }
      std::seed_seq seq(key.begin(), key.end());
      rng_.seed(seq);
      seeded_ = true;
    }
    if (rng_() % 20 == 0) return {sim::Action::kStop, std::log(1.0 / 20)};
    return {NoBlindForward(s, static_cast<sim::Action>(rng_() % 5)), std::log(19.0 / 100)};
  }
  std::unique_ptr<NavigatorAgent> Clone() const override { return std::make_unique<RandomNavigator>(seed_); }
  void SetSampling(std::optional<uint64_t> seed) override {
    if (!seed) return;
    rng_.seed(*seed);
    seeded_ = true;
  }
  std::string SaveState() const override {
    std::ostringstream out;
    out << "random " << rng_;
    return out.str();
  }
  absl::Status LoadState(absl::string_view state) override {
    if (!absl::StartsWith(state, "random ")) return absl::InvalidArgumentError("state: not a random navigator's state");
    std::istringstream in(std::string(state.substr(7)));
    std::mt19937_64 rng;
    if (!(in >> rng)) return absl::InvalidArgumentError("state: a random navigator's state, but unreadable");
    rng_ = rng;
    seeded_ = true;
    return absl::OkStatus();
  }

 private:
  uint64_t seed_;
  std::mt19937_64 rng_;
  std::string target_;
  bool seeded_ = false;  // false from Reset to the first Act of a new game
};

// Forward whenever it can, else turn right; stops after 40 actions.
class ForwardNavigator final : public NavigatorAgent {
 public:
  std::string name() const override { return "forward"; }
  void Reset(const EpisodeContext&) override {}
  void Update(const EpisodeContext&) override {}
  NavStep Act(const sim::NavState& s) override {
    if (s.steps() >= 40) return {sim::Action::kStop};
    return {s.Navigable().empty() ? sim::Action::kRight : sim::Action::kForward};
  }
  std::unique_ptr<NavigatorAgent> Clone() const override { return std::make_unique<ForwardNavigator>(); }
  std::string SaveState() const override { return "forward"; }
  absl::Status LoadState(absl::string_view state) override {
    return state == "forward" ? absl::OkStatus() : absl::InvalidArgumentError("state: not a forward navigator's state");
  }
};

class LearnedNavigator final : public NavigatorAgent {
 public:
  // `afresh`: trained per exchange (manifest examples "exchange"), so each new dialogue starts afresh.
  LearnedNavigator(Navigator model, std::shared_ptr<const Vocab> vocab, History history,
                   std::shared_ptr<const sim::FeatureStore> features, std::shared_ptr<StepBatcher> batcher,
                   std::shared_ptr<HistoryCache> cache, bool afresh, int restart_every)
      : model_(std::move(model)), vocab_(std::move(vocab)), history_(history), features_(std::move(features)),
        batcher_(std::move(batcher)), cache_(std::move(cache)), afresh_(afresh), restart_every_(restart_every) {
    model_->eval();
  }
  std::string name() const override { return "learned"; }
  bool batches() const override { return batcher_ != nullptr; }
  void Reset(const EpisodeContext& c) override { Begin(c, Encode(c)); }
  void Update(const EpisodeContext& c) override {
    if (afresh_) {
      Reset(c);
      return;
    }
    // New dialogue: the history is encoded again; the decoder's recurrent state carries on (the
    // released code re-initialised it here, losing the navigation memory: brief B7).
    torch::NoGradGuard no_grad;
    const torch::Tensor h = state_.h, c_state = state_.c;
    const int64_t prev = prev_;
    Begin(c, Encode(c));  // a restart goes back to the new dialogue's encoding
    prev_ = prev;
    state_.h = h;
    state_.c = c_state;
  }
  NavStep Act(const sim::NavState& s) override {
    torch::NoGradGuard no_grad;
    Restart();
    const torch::Tensor feature = Feature(s);
    const torch::Tensor prev = torch::full({1}, prev_, torch::kInt64);
    torch::Tensor logits = batcher_ ? batcher_->Step(state_, prev_, feature) : model_->Step(state_, prev, feature);
    return Choose(s, logits);
  }
  // The clones' decoder steps as one batch of the batcher (the rows of one dialogue context attend
  // over it once).
  std::vector<NavStep> ActAll(std::span<NavigatorAgent* const> agents,
                              std::span<const sim::NavState* const> states) const override {
    std::vector<LearnedNavigator*> own = Clones(agents);
    if (own.empty()) return NavigatorAgent::ActAll(agents, states);
    torch::NoGradGuard no_grad;
    std::vector<NavigatorState*> rows;
    std::vector<int64_t> prev;
    std::vector<torch::Tensor> features;
    for (size_t i = 0; i < own.size(); ++i) {
      own[i]->Restart();
      rows.push_back(&own[i]->state_);
      prev.push_back(own[i]->prev_);
      features.push_back(own[i]->Feature(*states[i]));
    }
    std::vector<torch::Tensor> logits = batcher_->StepMany(rows, prev, features);
    std::vector<NavStep> out;
    for (size_t i = 0; i < own.size(); ++i) out.push_back(own[i]->Choose(*states[i], logits[i]));
    return out;
  }
  std::vector<std::optional<double>> NextEntropies(std::span<NavigatorAgent* const> agents,
                                                   std::span<const sim::NavState* const> states) const override {
    std::vector<LearnedNavigator*> own;
    for (NavigatorAgent* a : agents) {
      auto* l = dynamic_cast<LearnedNavigator*>(a);
      if (l == nullptr || l->model_.get() != model_.get()) return NavigatorAgent::NextEntropies(agents, states);
      own.push_back(l);
    }
    torch::NoGradGuard no_grad;
    // Each on a copy of its state (Step assigns new h and c; the context is shared, never written).
    std::vector<NavigatorState> copies;
    std::vector<int64_t> prev;
    std::vector<torch::Tensor> features;
    for (size_t i = 0; i < own.size(); ++i) {
      copies.push_back(own[i]->state_);
      prev.push_back(own[i]->prev_);
      features.push_back(own[i]->Feature(*states[i]));
    }
    std::vector<torch::Tensor> logits;
    if (batcher_ && own.size() > 1) {
      std::vector<NavigatorState*> rows;
      for (NavigatorState& c : copies) rows.push_back(&c);
      logits = batcher_->StepMany(rows, prev, features);
    } else {
      for (size_t i = 0; i < own.size(); ++i) {
        logits.push_back(batcher_ ? batcher_->Step(copies[i], prev[i], features[i])
                                  : own[i]->model_->Step(copies[i], torch::full({1}, prev[i], torch::kInt64), features[i]));
      }
    }
    std::vector<std::optional<double>> out;
    for (size_t i = 0; i < own.size(); ++i) out.push_back(Entropy(*states[i], logits[i].clone()));
    return out;
  }
  // The clones' distinct histories encoded as one batch (each once; cached ones not at all), in the
  // same two pieces as Encode's.
  void ResetAll(std::span<NavigatorAgent* const> agents, std::span<const EpisodeContext> contexts) const override {
    std::vector<LearnedNavigator*> own = Clones(agents);
    if (own.empty()) {
      NavigatorAgent::ResetAll(agents, contexts);
      return;
    }
    torch::NoGradGuard no_grad;
    std::map<std::vector<int64_t>, size_t> index;
    std::vector<Pieces> distinct;
    std::vector<size_t> of(own.size());
    for (size_t i = 0; i < own.size(); ++i) {
      const EpisodeContext& c = contexts[i];
      const std::vector<int> ids = vocab_->EncodeHistory(c.dialogue, c.target, c.history.value_or(history_));
      const int64_t real = std::max<int64_t>(1, std::count_if(ids.begin(), ids.end(), [](int id) { return id != kPad; }));
      std::vector<int64_t> key(ids.begin(), ids.begin() + real);
      const auto [at, added] = index.try_emplace(key, distinct.size());
      if (added) {
        Pieces p;
        p.key = std::move(key);
        p.history = torch::tensor(std::vector<int64_t>(ids.begin(), ids.end()), torch::kInt64).unsqueeze(0);
        distinct.push_back(std::move(p));
      }
      of[i] = at->second;
    }
    std::vector<Pieces*> todo;
    for (Pieces& p : distinct) {
      if (cache_) {
        if (std::optional<NavigatorState> found = cache_->Find(p.key)) {
          p.state = *std::move(found);
          continue;
        }
      }
      Plan(p);
      todo.push_back(&p);
    }
    // The dialogues (from their encoded prefixes), then the targets: two batches.
    for (const bool dialogue : {true, false}) {
      std::vector<StepBatcher::EncodeInput> inputs;
      std::vector<Pieces*> run;
      for (Pieces* p : todo) {
        const size_t a = dialogue ? p->from : p->tar, b = dialogue ? p->tar : p->key.size();
        if (b <= a) continue;
        inputs.push_back({torch::tensor(std::vector<int64_t>(p->key.begin() + a, p->key.begin() + b), torch::kInt64).unsqueeze(0),
                          p->h, p->c});
        run.push_back(p);
      }
      std::vector<NavigatorImpl::EncoderRun> runs = batcher_->RunEncoderMany(inputs);
      for (size_t k = 0; k < run.size(); ++k) {
        Pieces& p = *run[k];
        p.outs.push_back(std::move(runs[k].out));
        p.h = std::move(runs[k].h);
        p.c = std::move(runs[k].c);
        if (dialogue && p.whole) {
          cache_->Put(std::vector<int64_t>(p.key.begin(), p.key.begin() + static_cast<std::ptrdiff_t>(p.tar)),
                      {torch::cat(p.outs, 1), p.h, p.c});
        }
      }
    }
    for (Pieces* p : todo) {
      p->state = own[0]->model_->StartDecoder(torch::cat(p->outs, 1), p->history.eq(0), p->h, p->c);
      if (cache_) cache_->Insert(p->key, p->state);
    }
    for (size_t i = 0; i < own.size(); ++i) own[i]->Begin(contexts[i], distinct[of[i]].state);
  }
  void SetSampling(std::optional<uint64_t> seed) override {
    if (seed) {
      rng_.emplace(*seed);
    } else {
      rng_.reset();
    }
  }
  std::unique_ptr<NavigatorAgent> Clone() const override {
    return std::make_unique<LearnedNavigator>(model_, vocab_, history_, features_, batcher_, cache_, afresh_, restart_every_);
  }
  std::string MetricsText() const override {
    std::string out;
    auto counter = [&out](const char* name, const char* help, double value) {
      absl::StrAppend(&out, "# HELP ", name, " ", help, "\n# TYPE ", name, " counter\n", name, " ",
                      absl::StrFormat("%.17g", value), "\n");
    };
    if (batcher_) {
      const StepBatcher::Usage u = batcher_->usage();
      counter("navchat_step_batches_total", "Decoder-step batches run (rows / batches = mean batch size).",
              static_cast<double>(u.step_batches));
      counter("navchat_step_rows_total", "Decoder steps run in batches.", static_cast<double>(u.step_rows));
      counter("navchat_step_seconds_total", "Seconds inside LibTorch for decoder steps.", u.step_seconds);
      counter("navchat_encode_batches_total", "History-encoding batches run.", static_cast<double>(u.encode_batches));
      counter("navchat_encode_rows_total", "Histories encoded in batches.", static_cast<double>(u.encode_rows));
      counter("navchat_encode_seconds_total", "Seconds inside LibTorch for encodings.", u.encode_seconds);
    }
    if (cache_) {
      counter("navchat_history_cache_hits_total", "Encoded histories found in the cache.", static_cast<double>(cache_->hits()));
      counter("navchat_history_cache_misses_total", "Encoded histories not in the cache.",
              static_cast<double>(cache_->misses()));
    }
    return out;
  }
  std::string Usage() const override {
    std::string out;
    if (batcher_) {
      const StepBatcher::Usage u = batcher_->usage();
      auto per = [](double a, int64_t b) { return b > 0 ? a / static_cast<double>(b) : 0.0; };
      out = absl::StrFormat(
          "encodings: %d batches, %.1f rows and %.0f LSTM steps a batch, %d tokens, %.1f s; decoder steps: %d batches, "
          "%.1f rows (%.1f dialogue contexts) a batch, %.1f s",
          u.encode_batches, per(u.encode_rows, u.encode_batches), per(u.encode_time_steps, u.encode_batches),
          u.encode_tokens, u.encode_seconds, u.step_batches, per(u.step_rows, u.step_batches), per(u.step_contexts, u.step_batches),
          u.step_seconds);
    }
    if (cache_) {
      absl::StrAppend(&out, out.empty() ? "" : "; ", "history cache: ", cache_->hits(), " hits, ", cache_->misses(),
                      " misses; dialogue prefixes: ", cache_->prefix_hits(), " found, ", cache_->prefix_misses(),
                      " not");
    }
    return out;
  }
  // "NVS2", hidden size, the previous action, the dialogue's turn count, then h and c as float32.
  std::string SaveState() const override {
    const int64_t H = model_->sizes.hidden;
    std::string out = "NVS2";
    const int64_t header[3] = {H, prev_, turns_};
    out.append(reinterpret_cast<const char*>(header), sizeof(header));
    for (const torch::Tensor& t : {state_.h, state_.c}) {
      const torch::Tensor x = t.contiguous();
      out.append(reinterpret_cast<const char*>(x.data_ptr<float>()), H * sizeof(float));
    }
    return out;
  }
  absl::Status LoadState(absl::string_view state) override {
    const int64_t H = model_->sizes.hidden;
    const size_t want = 4 + 3 * sizeof(int64_t) + 2 * H * sizeof(float);
    if (state.size() != want || !absl::StartsWith(state, "NVS2")) {
      return absl::InvalidArgumentError(
          absl::StrCat("state: ", state.size(), " bytes, not a learned navigator's state (", want, " bytes)"));
    }
    int64_t header[3];
    std::memcpy(header, state.data() + 4, sizeof(header));
    if (header[0] != H || header[1] < 0 || header[1] > kStartAction || header[2] < 0) {
      return absl::InvalidArgumentError("state: made by a navigator of another size");
    }
    // Trained per exchange, the navigator starts every exchange as each of its examples did: from the
    // new dialogue's encoding (Reset), not the state of the actions before it.
    if (afresh_ && header[2] != turns_) return absl::OkStatus();
    prev_ = header[1];
    const char* p = state.data() + 4 + sizeof(header);
    for (torch::Tensor* t : {&state_.h, &state_.c}) {
      *t = torch::empty({1, H});
      std::memcpy(t->data_ptr<float>(), p, H * sizeof(float));
      p += H * sizeof(float);
    }
    return absl::OkStatus();
  }

 private:
  // The decoder's start on a context whose history is encoded as `encoded`: what Reset and ResetAll
  // both do, so that a clone reset in a batch is the clone reset alone.
  void Begin(const EpisodeContext& c, NavigatorState encoded) {
    state_ = std::move(encoded);
    target_object_ = TargetObject(c.target);
    prev_ = kStartAction;
    turns_ = static_cast<int64_t>(c.dialogue.size());
    Started();
  }
  NavigatorState Encode(const EpisodeContext& c) {
    torch::NoGradGuard no_grad;
    const std::vector<int> ids = vocab_->EncodeHistory(c.dialogue, c.target, c.history.value_or(history_));
    // The key: the real tokens (Encode runs the LSTM over those only; the context is zero past them).
    const int64_t real = std::max<int64_t>(1, std::count_if(ids.begin(), ids.end(), [](int id) { return id != kPad; }));
    const std::vector<int64_t> key(ids.begin(), ids.begin() + real);
    auto encode = [&] {
      const torch::Tensor history = torch::tensor(std::vector<int64_t>(ids.begin(), ids.end()), torch::kInt64).unsqueeze(0);
      // Through the batcher, concurrent callers' histories are encoded together.
      return batcher_ ? EncodeInPieces(key, history) : model_->Encode(history);
    };
    return cache_ ? cache_->Get(key, encode) : encode();
  }
  // A history's encoding in two pieces: the dialogue (from the longest dialogue prefix encoded
  // before, when the history was not cut; kept for the next), then the target and <EOS>.
  struct Pieces {
    std::vector<int64_t> key;  // the history's real ids
    torch::Tensor history;     // [1, L], padded
    size_t tar = 0;            // where the target starts
    bool whole = false;        // nothing cut from the left (its dialogue prefix may be kept)
    size_t from = 0;           // ids encoded already (a stored dialogue prefix)
    std::vector<torch::Tensor> outs;
    torch::Tensor h, c;
    NavigatorState state;
  };
  void Plan(Pieces& p) const {
    const std::vector<int64_t>& key = p.key;
    const auto target = std::find(key.rbegin(), key.rend(), int64_t{kTar});
    p.tar = target == key.rend() ? 0 : static_cast<size_t>(key.rend() - target) - 1;
    p.whole = cache_ && key.size() < static_cast<size_t>(kHistoryLength);
    if (!p.whole || p.tar == 0) return;
    std::vector<size_t> ends;  // the dialogue's turn boundaries, and its end
    for (size_t k = 1; k < p.tar; ++k) {
      if (key[k] == kNav || key[k] == kOra) ends.push_back(k);
    }
    ends.push_back(p.tar);
    if (std::optional<HistoryCache::Prefix> prefix = cache_->Longest(key, ends)) {
      p.outs.push_back(prefix->out);
      p.h = prefix->h;
      p.c = prefix->c;
      p.from = static_cast<size_t>(prefix->out.size(1));
    }
  }
  NavigatorState EncodeInPieces(const std::vector<int64_t>& key, const torch::Tensor& history) {
    Pieces p;
    p.key = key;
    p.history = history;
    Plan(p);
    auto piece = [&](size_t a, size_t b) {
      const torch::Tensor ids = torch::tensor(std::vector<int64_t>(key.begin() + a, key.begin() + b), torch::kInt64);
      NavigatorImpl::EncoderRun run = batcher_->RunEncoder(ids.unsqueeze(0), p.h, p.c);
      p.outs.push_back(std::move(run.out));
      p.h = std::move(run.h);
      p.c = std::move(run.c);
    };
    if (p.tar > p.from) {
      piece(p.from, p.tar);
      if (p.whole) cache_->Put(std::vector<int64_t>(key.begin(), key.begin() + p.tar), {torch::cat(p.outs, 1), p.h, p.c});
    }
    piece(p.tar, key.size());
    return model_->StartDecoder(torch::cat(p.outs, 1), history.eq(0), p.h, p.c);
  }
  // The input feature of the view the navigator is at, [1, D] (zeros when the store has none).
  torch::Tensor Feature(const sim::NavState& s) const {
    torch::Tensor feature = torch::empty({1, NavigatorInputWidth(model_->sizes)});
    NavigatorInput(model_->sizes, *features_, s, target_object_, feature.data_ptr<float>());
    return feature;
  }
  // The entropy of the policy a step's logits [1, 6] give at `s` (forward masked as Choose masks it).
  static double Entropy(const sim::NavState& s, torch::Tensor logits) {
    if (s.Navigable().empty()) logits[0][static_cast<int>(sim::Action::kForward)] = -1e9f;
    return EntropyOf(torch::log_softmax(logits, 1).contiguous());
  }
  static double EntropyOf(const torch::Tensor& log_probs) {
    const float* lp = log_probs.data_ptr<float>();
    double h = 0;
    for (int a = 0; a < log_probs.size(1); ++a) {
      const double p = std::exp(static_cast<double>(lp[a]));
      if (p > 0) h -= p * static_cast<double>(lp[a]);
    }
    return h;
  }
  // The decoder's start from this dialogue's encoding, kept for Restart.
  void Started() {
    start_ = state_;
    since_start_ = 0;
  }
  // With restart_every_ = K > 0: every K actions without a new dialogue, the decoder starts again from
  // the dialogue's encoding, as a navigator trained per exchange does at each of a game's exchanges.
  void Restart() {
    if (restart_every_ > 0 && since_start_ >= restart_every_ && start_.h.defined()) {
      state_ = start_;
      prev_ = kStartAction;
      since_start_ = 0;
    }
    ++since_start_;
  }
  // The action from a step's logits [1, 6]: never forward with nothing in view; sampled or the argmax.
  NavStep Choose(const sim::NavState& s, torch::Tensor logits) {
    if (s.Navigable().empty()) logits[0][static_cast<int>(sim::Action::kForward)] = -1e9f;
    const torch::Tensor log_probs = torch::log_softmax(logits, 1).contiguous();
    const double entropy = EntropyOf(log_probs);
    if (rng_) {
      // Inverse CDF with one uniform draw, so a batched step that rounds differently in the last bits
      // still picks the same action (barring a draw within 1e-7 of a boundary).
      const float* lp = log_probs.data_ptr<float>();
      const double u = static_cast<double>((*rng_)() >> 11) * 0x1.0p-53;
      double cumulative = 0;
      prev_ = sim::kNumActions - 1;
      for (int a = 0; a < sim::kNumActions; ++a) {
        cumulative += std::exp(static_cast<double>(lp[a]));
        if (u < cumulative) {
          prev_ = a;
          break;
        }
      }
      if (std::exp(lp[prev_]) == 0) prev_ = logits.argmax(1).item<int64_t>();  // never an impossible move
    } else {
      prev_ = logits.argmax(1).item<int64_t>();
    }
    return {static_cast<sim::Action>(prev_), log_probs[0][prev_].item<double>(), entropy};
  }
  // `agents` as clones of this one over its batcher; empty when one is not (or there is no batcher).
  std::vector<LearnedNavigator*> Clones(std::span<NavigatorAgent* const> agents) const {
    std::vector<LearnedNavigator*> out;
    if (!batcher_ || agents.size() < 2) return out;
    for (NavigatorAgent* a : agents) {
      auto* own = dynamic_cast<LearnedNavigator*>(a);
      if (own == nullptr || own->batcher_ != batcher_ || own->model_.get() != model_.get()) return {};
      out.push_back(own);
    }
    return out;
  }
  Navigator model_;
  std::shared_ptr<const Vocab> vocab_;
  History history_;
  std::shared_ptr<const sim::FeatureStore> features_;
  std::shared_ptr<StepBatcher> batcher_;
  std::shared_ptr<HistoryCache> cache_;  // may be null
  bool afresh_ = false;
  int64_t turns_ = 0;  // of the dialogue encoded
  int target_object_ = -1;  // the episode's target, for the target cue
  NavigatorState state_;
  NavigatorState start_;      // state_ as Reset left it
  int since_start_ = 0;       // actions since then, or since the last restart
  int restart_every_ = 0;     // 0: never (the decoder carries on until the dialogue changes)
  int64_t prev_ = kStartAction;
  std::optional<std::mt19937_64> rng_;  // set: sample actions
};

class ScriptedSpeaker final : public SpeakerAgent {
 public:
  explicit ScriptedSpeaker(uint64_t seed) : seed_(seed) {}
  std::string name() const override { return "scripted"; }
  std::vector<Utterance> Ask(const sim::Scene& scene, int viewpoint, int view, absl::string_view target, int turn,
                             const SpeakOptions& o) override {
    std::vector<Utterance> out;
    for (int i = 0; i < std::max(1, o.n); ++i) {
      out.push_back({sim::ScriptedQuestioner(Seed(o, i)).Ask(scene, viewpoint, view, target, turn)});
    }
    return out;
  }
  std::vector<Utterance> Answer(const sim::Scene& scene, int viewpoint, double heading, std::span<const int> path,
                                absl::string_view target, std::span<const int> ends, absl::string_view question,
                                const SpeakOptions& o) override {
    std::vector<Utterance> out;
    for (int i = 0; i < std::max(1, o.n); ++i) {
      out.push_back({sim::ScriptedGuide(Seed(o, i)).Answer(scene, viewpoint, heading, path, target, ends, question)});
    }
    return out;
  }

 private:
  // The first utterance is the agent's own phrasing; the others vary it.
  uint64_t Seed(const SpeakOptions& o, int i) const { return i == 0 ? seed_ : seed_ ^ (o.seed * 0x9e3779b97f4a7c15ULL + i); }
  uint64_t seed_;
};

class LearnedSpeaker final : public SpeakerAgent {
 public:
  LearnedSpeaker(Speaker model, Vocab vocab, std::shared_ptr<const sim::FeatureStore> features, AnswerViews answer_views,
                 std::shared_ptr<SpeakerBatcher> batcher)
      : model_(std::move(model)),
        vocab_(std::move(vocab)),
        features_(std::move(features)),
        answer_views_(answer_views),
        batcher_(std::move(batcher)) {
    model_->eval();
  }
  std::string name() const override { return "learned"; }
  std::string Usage() const override {
    if (!batcher_) return "";
    const SpeakerBatcher::Usage u = batcher_->usage();
    auto per = [&](int64_t x) { return u.batches > 0 ? static_cast<double>(x) / static_cast<double>(u.batches) : 0.0; };
    return absl::StrFormat("speaker words: %d batches, %.1f calls and %.1f rows a batch, %.1f s", u.batches, per(u.calls),
                           per(u.rows), u.seconds);
  }
  std::vector<Utterance> Ask(const sim::Scene& scene, int viewpoint, int view, absl::string_view target, int,
                             const SpeakOptions& o) override {
    std::vector<std::vector<float>> img, can;
    SpeakerViews(*features_, scene, std::vector<int>{viewpoint}, (view % sim::kHeadingSteps) * sim::kAngleStep, &img, &can);
    return Decode(img, can, SpeakerPrefix(vocab_, target, "", false), o);
  }
  std::vector<Utterance> Answer(const sim::Scene& scene, int, double heading, std::span<const int> path,
                                absl::string_view target, std::span<const int>, absl::string_view question,
                                const SpeakOptions& o) override {
    std::vector<std::vector<float>> img, can;
    GuideViews(*features_, scene, path, heading, answer_views_, &img, &can);
    return Decode(img, can, SpeakerPrefix(vocab_, target, question, true), o);
  }

 private:
  std::vector<Utterance> Decode(const std::vector<std::vector<float>>& img, const std::vector<std::vector<float>>& can,
                                const std::vector<int64_t>& prefix, const SpeakOptions& o) {
    // The greedy decode and the samples in one batch (one pass over the weights a word for all n).
    torch::Generator rng = at::detail::createCPUGenerator(o.seed);
    const std::vector<Decoded> out =
        o.n > 1 ? SpeakerGenerate(model_, img, can, prefix, o.n, o.temperature, 40, &rng, /*first_greedy=*/true, false,
                                  batcher_.get())
                : SpeakerGenerate(model_, img, can, prefix, 1, 0.0, 40, nullptr, false, false, batcher_.get());
    std::vector<Utterance> result;
    for (const Decoded& d : out) {
      result.push_back({vocab_.DecodeWords(std::vector<int>(d.words.begin(), d.words.end())), d.log_prob});
    }
    return result;
  }
  Speaker model_;
  Vocab vocab_;
  std::shared_ptr<const sim::FeatureStore> features_;
  AnswerViews answer_views_;
  std::shared_ptr<SpeakerBatcher> batcher_;  // may be null
};

template <typename Model>
struct Learned {
  Model model;
  Vocab vocab;
  Manifest manifest;
};

template <typename Model>
absl::StatusOr<Learned<Model>> LoadLearned(const std::string& dir, const std::string& kind,
                                                    const sim::FeatureStore* features) {
  absl::StatusOr<Manifest> m = ReadManifest(dir);
  if (!m.ok()) return m.status();
  if (m->kind != kind) return absl::InvalidArgumentError(absl::StrCat(dir, ": a ", m->kind, " checkpoint, not a ", kind));
  if (features == nullptr || features->dim() != m->sizes.feature) {
    return absl::InvalidArgumentError(absl::StrCat(dir, ": trained on ", m->sizes.feature, "-d features (", m->feature_kind,
                                                   "), the feature store has ", features ? features->dim() : 0));
  }
  if (absl::Status st = CheckTargetCue(m->sizes, *features); !st.ok()) {
    return absl::InvalidArgumentError(absl::StrCat(dir, ": ", st.message()));
  }
  absl::StatusOr<Vocab> vocab = Vocab::Load(dir + "/vocab.txt");
  if (!vocab.ok()) return vocab.status();
  Model model(m->sizes);
  if (absl::Status st = LoadWeights(dir, *model); !st.ok()) return st;
  return Learned<Model>{std::move(model), *std::move(vocab), *std::move(m)};
}

}  // namespace

std::unique_ptr<NavigatorAgent> MakeLearnedNavigator(Navigator model, std::shared_ptr<const Vocab> vocab, History history,
                                                     std::shared_ptr<const sim::FeatureStore> features, bool afresh,
                                                     int max_batch, int history_cache, int batch_workers,
                                                     int restart_every) {
  std::shared_ptr<StepBatcher> batcher;
  if (max_batch > 1) {
    model->eval();
    batcher = std::make_shared<StepBatcher>(model, max_batch, std::chrono::microseconds(300), batch_workers);
  }
  std::shared_ptr<HistoryCache> cache;
  if (history_cache > 0) cache = std::make_shared<HistoryCache>(history_cache);
  return std::make_unique<LearnedNavigator>(std::move(model), std::move(vocab), history, std::move(features),
                                            std::move(batcher), std::move(cache), afresh, restart_every);
}

std::unique_ptr<SpeakerAgent> MakeLearnedSpeaker(Speaker model, Vocab vocab, std::shared_ptr<const sim::FeatureStore> features,
                                                 AnswerViews answer_views, std::shared_ptr<SpeakerBatcher> batcher) {
  return std::make_unique<LearnedSpeaker>(std::move(model), std::move(vocab), std::move(features), answer_views,
                                          std::move(batcher));
}

absl::StatusOr<std::unique_ptr<NavigatorAgent>> MakeNavigator(const std::string& spec,
                                                              std::shared_ptr<const sim::FeatureStore> features,
                                                              uint64_t seed, int max_batch, int history_cache,
                                                              int batch_workers, int restart_every) {
  if (spec == "teacher") return std::make_unique<TeacherNavigator>();
  if (spec == "random") return std::make_unique<RandomNavigator>(seed);
  if (spec == "forward") return std::make_unique<ForwardNavigator>();
  if (absl::StartsWith(spec, "learned:")) {
    auto loaded = LoadLearned<Navigator>(spec.substr(8), "navigator", features.get());
    if (!loaded.ok()) return loaded.status();
    absl::StatusOr<History> history = ParseHistory(loaded->manifest.history);
    if (!history.ok()) return history.status();
    return MakeLearnedNavigator(std::move(loaded->model), std::make_shared<const Vocab>(std::move(loaded->vocab)), *history,
                                features, loaded->manifest.examples == "exchange", max_batch, history_cache,
                                batch_workers, restart_every);
  }
  return absl::InvalidArgumentError(absl::StrCat("navigator '", spec, "': expected teacher, random, forward or learned:DIR"));
}

absl::StatusOr<std::unique_ptr<SpeakerAgent>> MakeSpeaker(const std::string& spec,
                                                          std::shared_ptr<const sim::FeatureStore> features,
                                                          uint64_t seed, int max_batch) {
  if (spec == "scripted") return std::make_unique<ScriptedSpeaker>(seed);
  if (absl::StartsWith(spec, "learned:")) {
    auto loaded = LoadLearned<Speaker>(spec.substr(8), "speaker", features.get());
    if (!loaded.ok()) return loaded.status();
    absl::StatusOr<AnswerViews> views = CheckpointAnswerViews(spec.substr(8), loaded->manifest, features.get());
    if (!views.ok()) return views.status();
    auto batcher = max_batch > 1 ? std::make_shared<SpeakerBatcher>(loaded->model, max_batch) : nullptr;
    return MakeLearnedSpeaker(std::move(loaded->model), std::move(loaded->vocab), features, *views, std::move(batcher));
  }
  return absl::InvalidArgumentError(absl::StrCat("speaker '", spec, "': expected scripted or learned:DIR"));
}

std::string ModelVersion(const std::string& spec) {
  if (!absl::StartsWith(spec, "learned:")) return "";
  absl::StatusOr<Manifest> m = ReadManifest(spec.substr(8));
  if (!m.ok()) return "";
  return absl::StrCat(m->kind, " trained on ", m->data, ", ", m->iterations, " iterations, seed ", m->seed,
                      m->history.empty() ? "" : absl::StrCat(", history ", m->history), ", commit ", m->commit);
}

}  // namespace navchat::agents
