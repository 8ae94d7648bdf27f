#include "agents/rmm.h"

#include <array>
#include <chrono>
#include <filesystem>
#include <fstream>
#include <numeric>
#include <optional>
#include <random>
#include <thread>

#include <unistd.h>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "agents/distributed.h"
#include "agents/learned_agents.h"
#include "agents/local_agents.h"
#include "agents/rollout.h"
#include "agents/teacher.h"
#include "engine/convert.h"
#include "engine/executor.h"
#include "engine/game.h"
#include "engine/local_simulator.h"
#include "nlohmann/json.hpp"
#include "simulator/bleu.h"
#include "simulator/json_util.h"
#include "simulator/language.h"
#include "simulator/metrics.h"
#include "simulator/planner.h"

namespace navchat::agents {
namespace {

namespace F = torch::nn::functional;
namespace fs = std::filesystem;
using engine::MixSeed;

double Seconds(std::chrono::steady_clock::time_point since) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - since).count();
}

v1::Episode EpisodeProto(const sim::Episode& ep) {
  v1::Episode out;
  out.set_episode_id(ep.view.id);
  out.set_scan(ep.view.scan);
  out.set_target(ep.view.target);
  return out;
}

v1::HistoryCondition ConditionOf(History h) {
  switch (h) {
    case History::kTarget: return v1::HISTORY_TARGET;
    case History::kLastQa: return v1::HISTORY_LAST_QA;
    case History::kAllQa: return v1::HISTORY_ALL;
  }
  return v1::HISTORY_ALL;
}

}  // namespace

std::string RmmLog::Json() const {
  nlohmann::json j = {{"iteration", iteration}, {"games", games}, {"loss", loss}, {"ce", ce}, {"actor", actor},
                      {"critic", critic}, {"speaker_ce", speaker_ce}, {"speaker_pg", speaker_pg}, {"speaker_kl", speaker_kl}, {"reward", reward},
                      {"advantage", advantage}, {"steps", steps}, {"play_s", play_seconds}, {"learn_s", learn_seconds},
                      {"forward_s", forward_seconds}, {"backward_s", backward_seconds}, {"games_per_s", games_per_second}};
  if (val_gp) j["val_gp"] = *val_gp;
  for (const auto& [name, value] : val_language) j[name] = value;
  return j.dump();
}

struct RmmTrainer::Impl {
  std::shared_ptr<const sim::World> world;
  std::shared_ptr<const sim::FeatureStore> features;
  std::vector<sim::Episode> train, val;
  std::vector<SpeakerExample> speaker_examples;
  std::shared_ptr<const Vocab> vocab;
  Manifest navigator_manifest, speaker_manifest;
  AnswerViews answer_views = AnswerViews::kPath;
  bool afresh = false;
  std::unique_ptr<torch::optim::Adam> navigator_opt;
  std::unique_ptr<torch::optim::RMSprop> speaker_opt;
  Speaker reference{nullptr};  // the pretrained speaker, frozen: the anchor of speaker_kl
  LanguageValidation language;
  // In-process simulators (when no remote one was given): train and validation games.
  std::unique_ptr<engine::LocalSimulator> train_local, val_local;
  RmmSimulator train_sim, val_sim;
  std::vector<std::vector<double>> to_goal;  // per training game, for the teacher
};

RmmTrainer::RmmTrainer(std::unique_ptr<Impl> impl, Navigator navigator, Speaker speaker, RmmOptions options)
    : impl_(std::move(impl)), navigator_(std::move(navigator)), speaker_(std::move(speaker)), o_(std::move(options)) {}

RmmTrainer::~RmmTrainer() = default;

absl::StatusOr<std::unique_ptr<RmmTrainer>> RmmTrainer::Create(
    std::shared_ptr<const sim::World> world, std::shared_ptr<const sim::FeatureStore> features,
    std::vector<sim::Episode> train, std::vector<sim::Episode> val, std::vector<SpeakerExample> speaker_examples,
    Navigator navigator, Manifest navigator_manifest, Speaker speaker, Manifest speaker_manifest, Vocab vocab,
    RmmOptions o, std::optional<RmmSimulator> sim) {
  if (navigator_manifest.kind != "navigator") {
    return absl::InvalidArgumentError(absl::StrCat("navigator: a ", navigator_manifest.kind, " checkpoint"));
  }
  if (speaker_manifest.kind != "speaker") {
    return absl::InvalidArgumentError(absl::StrCat("speaker: a ", speaker_manifest.kind, " checkpoint"));
  }
  for (const Manifest* m : {&navigator_manifest, &speaker_manifest}) {
    if (m->sizes.feature != features->dim()) {
      return absl::InvalidArgumentError(absl::StrCat(m->kind, ": trained on ", m->sizes.feature, "-d features (",
                                                     m->feature_kind, "), these are ", features->dim(), "-d"));
    }
    if (m->sizes.vocab != vocab.size()) {
      return absl::InvalidArgumentError(
          absl::StrCat(m->kind, ": a vocabulary of ", m->sizes.vocab, " words, the trainer's has ", vocab.size()));
    }
  }
  if (absl::Status st = CheckTargetCue(navigator_manifest.sizes, *features); !st.ok()) {
    return absl::InvalidArgumentError(absl::StrCat("navigator: ", st.message()));
  }
  if (train.empty()) return absl::InvalidArgumentError("training games: none");
  if (o.batch < 1 || o.iterations < 0 || o.checkpoint_every < 1 || o.val_every < 0) {
    return absl::InvalidArgumentError("batch and checkpoint_every must be >= 1, iterations and val_every >= 0");
  }
  if (o.train_speaker && o.weights.speaker_ce != 0 && speaker_examples.empty()) {
    return absl::InvalidArgumentError("speaker data: no question-answer pairs for the speaker's cross-entropy");
  }
  auto impl = std::make_unique<Impl>();
  impl->world = world;
  impl->features = features;
  absl::StatusOr<AnswerViews> views = ParseAnswerViews(speaker_manifest.answer_views);
  if (!views.ok()) return views.status();
  if (absl::Status st = CheckAnswerViews(*views, *features); !st.ok()) return st;
  impl->answer_views = *views;
  impl->afresh = navigator_manifest.examples == "exchange";
  for (const sim::Episode& ep : train) {
    const sim::Scene* scene = world->Find(ep.view.scan);
    if (scene == nullptr) return absl::InvalidArgumentError(absl::StrCat("training game ", ep.view.id, ": scan ", ep.view.scan, " is not in the world"));
    if (ep.goal.end_viewpoints.empty()) {
      return absl::InvalidArgumentError(absl::StrCat("training game ", ep.view.id, ": no goal viewpoints"));
    }
    impl->to_goal.push_back(sim::ForwardDistances(*scene, ep.goal.end_viewpoints));
  }
  impl->train = std::move(train);
  impl->val = std::move(val);
  impl->speaker_examples = std::move(speaker_examples);
  impl->vocab = std::make_shared<const Vocab>(std::move(vocab));
  impl->navigator_manifest = std::move(navigator_manifest);
  impl->speaker_manifest = std::move(speaker_manifest);
  impl->navigator_opt = std::make_unique<torch::optim::Adam>(
      navigator->parameters(), torch::optim::AdamOptions(o.navigator_lr).weight_decay(o.navigator_weight_decay));
  impl->speaker_opt =
      std::make_unique<torch::optim::RMSprop>(speaker->parameters(), torch::optim::RMSpropOptions(o.speaker_lr));
  if (o.weights.speaker_kl < 0) return absl::InvalidArgumentError("speaker_kl: a weight below 0");
  if (o.train_speaker && o.weights.speaker_kl != 0) {
    // A copy of the speaker as it comes (pretrained; a resumed run restores the trained one afterwards).
    impl->reference = Speaker(speaker->sizes);
    torch::NoGradGuard no_grad;
    const std::vector<torch::Tensor> from = speaker->parameters(), to = impl->reference->parameters();
    for (size_t k = 0; k < from.size(); ++k) to[k].copy_(from[k]);
    for (torch::Tensor& p : impl->reference->parameters()) p.set_requires_grad(false);
    impl->reference->eval();
  }
  if (sim) {
    impl->train_sim = impl->val_sim = *sim;
  } else {
    impl->train_local = engine::MakeLocalSimulator(world, "train", impl->train);
    impl->val_local = engine::MakeLocalSimulator(world, "val", impl->val);
    impl->train_sim = {impl->train_local.get(), impl->train_local.get(), impl->train_local.get(), "guide"};
    impl->val_sim = {impl->val_local.get(), impl->val_local.get(), impl->val_local.get(), "guide"};
  }
  o.game.set_rule(v1::BRANCH_RULE_PROGRESS);
  o.game.set_history(ConditionOf(o.history));
  return std::unique_ptr<RmmTrainer>(new RmmTrainer(std::move(impl), std::move(navigator), std::move(speaker), std::move(o)));
}

std::vector<torch::Tensor> RmmTrainer::Parameters() {
  std::vector<torch::Tensor> out = navigator_->parameters();
  if (o_.train_speaker) {
    for (const torch::Tensor& p : speaker_->parameters()) out.push_back(p);
  }
  return out;
}

std::vector<const sim::Episode*> RmmTrainer::Games(int iteration) const {
  // Epochs of shuffled training games, each epoch's order from the seed: game k of iteration i is
  // position (i-1)*batch + k of the concatenated epochs, found without replaying earlier iterations.
  const size_t n = impl_->train.size();
  std::vector<const sim::Episode*> out;
  std::vector<size_t> order;
  int64_t epoch = -1;
  for (int k = 0; k < o_.batch; ++k) {
    const int64_t at = static_cast<int64_t>(iteration - 1) * o_.batch + k;
    if (at / static_cast<int64_t>(n) != epoch) {
      epoch = at / static_cast<int64_t>(n);
      order.resize(n);
      std::iota(order.begin(), order.end(), 0);
      std::mt19937_64 rng(MixSeed(o_.seed, {17, static_cast<uint64_t>(epoch)}));
      std::shuffle(order.begin(), order.end(), rng);
    }
    out.push_back(&impl_->train[order[static_cast<size_t>(at % static_cast<int64_t>(n))]]);
  }
  return out;
}

uint64_t RmmTrainer::GameSeed(int iteration, int k) const {
  return MixSeed(o_.seed, {19, static_cast<uint64_t>(iteration), static_cast<uint64_t>(k)});
}

absl::StatusOr<std::vector<v1::GameRecord>> RmmTrainer::Play(const std::vector<const sim::Episode*>& games,
                                                              const v1::GameOptions& options,
                                                              const std::vector<uint64_t>& seeds, bool validation) {
  const RmmSimulator& sim = validation ? impl_->val_sim : impl_->train_sim;
  std::unique_ptr<NavigatorAgent> agent = MakeLearnedNavigator(navigator_, impl_->vocab, o_.history, impl_->features,
                                                               impl_->afresh, o_.max_batch, o_.history_cache, o_.batch_workers);
  NavigatorAgent* agent_view = agent.get();
  // The questioner's and the guide's words, of every game and branch in flight, in batched steps.
  auto speaker_batcher = o_.speaker_max_batch > 1 ? std::make_shared<SpeakerBatcher>(speaker_, o_.speaker_max_batch) : nullptr;
  LocalNavigator navigator(impl_->world, std::move(agent),
                           MakeLearnedSpeaker(speaker_, *impl_->vocab, impl_->features, impl_->answer_views, speaker_batcher),
                           sim.navigator, nullptr, AgentInfoFor("navigator", "rmm-trainer"));
  LocalGuide guide(impl_->world,
                   MakeLearnedSpeaker(speaker_, *impl_->vocab, impl_->features, impl_->answer_views, speaker_batcher),
                   sim.guide, AgentInfoFor("guide", "rmm-trainer"));
  const int n = std::max(1, options.branches()), r = options.rollouts() > 0 ? options.rollouts() : n;
  // Every branch rollout of every game at once, so the batcher sees them together.
  engine::Executor executor(static_cast<int>(games.size()) * std::max(n, n * n * r) + 4);
  engine::GameEngine engine({sim.navigator, &navigator, &guide, sim.guide_name}, &executor);
  std::vector<absl::StatusOr<v1::GameRecord>> results(games.size(), absl::InternalError("not played"));
  std::vector<std::thread> threads;
  for (size_t k = 0; k < games.size(); ++k) {
    threads.emplace_back([&, k] {
      v1::GameOptions o = options;
      o.set_seed(seeds[k]);
      results[k] = engine.Play(EpisodeProto(*games[k]), o, sim.evaluator);
    });
  }
  for (std::thread& t : threads) t.join();
  const engine::Usage& u = engine.usage();
  const SpeakerBatcher::Usage su = speaker_batcher ? speaker_batcher->usage() : SpeakerBatcher::Usage{};
  last_usage_ = absl::StrFormat(
      "questions %.1f s, answers %.1f s, rollouts %.1f s (summed over threads); %s; speaker words: %d batches, %.1f "
      "calls and %.1f rows a batch, %.1f s",
      u.ask_us * 1e-6, u.guide_us * 1e-6, (u.navigator_us - u.ask_us) * 1e-6, agent_view->Usage(), su.batches,
      su.batches > 0 ? static_cast<double>(su.calls) / static_cast<double>(su.batches) : 0.0,
      su.batches > 0 ? static_cast<double>(su.rows) / static_cast<double>(su.batches) : 0.0, su.seconds);
  std::vector<v1::GameRecord> out;
  for (size_t k = 0; k < games.size(); ++k) {
    if (!results[k].ok()) {
      return absl::Status(results[k].status().code(),
                          absl::StrCat("game ", games[k]->view.id, ": ", results[k].status().message()));
    }
    if (!results[k]->score_error().empty()) {
      return absl::FailedPreconditionError(
          absl::StrCat("game ", games[k]->view.id, ": no score (", results[k]->score_error(), ")"));
    }
    out.push_back(*std::move(results[k]));
  }
  return out;
}

absl::StatusOr<GameLosses> RmmTrainer::Losses(const sim::Episode& ep, const v1::GameRecord& record, uint64_t seed) {
  absl::StatusOr<std::vector<GameLosses>> out = BatchLosses({&ep}, {&record}, {seed});
  if (!out.ok()) return out.status();
  return std::move(out->front());
}

absl::StatusOr<std::vector<GameLosses>> RmmTrainer::BatchLosses(const std::vector<const sim::Episode*>& eps,
                                                                const std::vector<const v1::GameRecord*>& records,
                                                                const std::vector<uint64_t>& seeds) {
  const Impl& m = *impl_;
  if (eps.size() != records.size() || eps.size() != seeds.size() || eps.empty()) {
    return absl::InvalidArgumentError(absl::StrCat("losses: ", eps.size(), " games, ", records.size(), " records, ",
                                                   seeds.size(), " seeds"));
  }
  // Each exchange's dialogue holds from its nav_idx to the next exchange's: a segment. A chain is a run
  // of decoder steps from one state: a navigator trained per exchange starts each exchange afresh (as it
  // played: the agent resets at a new dialogue), another carries its state through the game.
  struct Segment {
    int from = 0, to = 0;
    std::vector<Turn> dialogue;
  };
  struct Chain {
    int from, to;  // actions [from, to), and the state after the last when it is the game's end
  };
  struct Game {
    const sim::Episode* ep = nullptr;
    int target_object = -1;  // TargetObject(ep's target): the navigator's target cue
    const v1::GameRecord* record = nullptr;
    size_t index = 0;  // in the training games
    int T = 0;
    bool stopped = false;
    std::vector<sim::Action> actions;
    std::vector<sim::NavState> states;  // along the trajectory (and the one reached, when it ran out of actions)
    std::vector<Segment> segments;
    std::vector<int> segment_of;  // per state: its segment
    std::vector<Chain> chains;
    int64_t first_segment = 0;  // its first row of the batch's histories
  };
  std::vector<Game> games(eps.size());
  std::vector<GameLosses> out(eps.size());
  int64_t S = 0, R = 0;
  for (size_t g = 0; g < eps.size(); ++g) {
    Game& G = games[g];
    const sim::Episode& ep = *eps[g];
    const v1::GameRecord& record = *records[g];
    G.ep = &ep;
    G.target_object = TargetObject(ep.view.target);
    G.record = &record;
    G.index = static_cast<size_t>(&ep - m.train.data());
    if (m.world->Find(ep.view.scan) == nullptr || &ep < m.train.data() || G.index >= m.train.size()) {
      return absl::InvalidArgumentError(absl::StrCat("game ", ep.view.id, ": not a training game"));
    }
    const int T = G.T = record.actions_size();
    if (record.trajectory_size() != T + 1) {
      return absl::InternalError(absl::StrCat("game ", ep.view.id, ": ", T, " actions, ", record.trajectory_size(),
                                              " observations"));
    }
    int moves = 0;
    for (int t = 0; t < T; ++t) {
      absl::StatusOr<sim::Action> a = engine::FromProto(record.actions(t));
      if (!a.ok()) return a.status();
      G.actions.push_back(*a);
      moves += *a != sim::Action::kStop;
    }
    G.stopped = T > 0 && G.actions.back() == sim::Action::kStop;
    if (record.score().gp_per_point_size() != moves + 1) {
      return absl::InternalError(absl::StrCat("game ", ep.view.id, ": the score has ", record.score().gp_per_point_size(),
                                              " trajectory points for ", moves, " moves"));
    }
    for (int t = 0; t <= T; ++t) {
      if (t == T && G.stopped) break;
      absl::StatusOr<sim::NavState> s = StateOf(*m.world, record.trajectory(t));
      if (!s.ok()) return s.status();
      G.states.push_back(*std::move(s));
    }
    std::vector<Turn> dialogue;
    int e = 0;
    for (int from = 0; from < T;) {
      while (e < record.exchanges_size() && record.exchanges(e).nav_idx() <= from) {
        dialogue.push_back({true, record.exchanges(e).question()});
        dialogue.push_back({false, record.exchanges(e).answer()});
        ++e;
      }
      const int to = e < record.exchanges_size() ? std::min(T, record.exchanges(e).nav_idx()) : T;
      G.segments.push_back({from, to, dialogue});
      from = to;
    }
    G.segment_of.assign(T + 1, 0);
    for (size_t s = 0; s < G.segments.size(); ++s) {
      for (int t = G.segments[s].from; t < G.segments[s].to; ++t) G.segment_of[t] = static_cast<int>(s);
    }
    G.segment_of[T] = static_cast<int>(G.segments.size()) - 1;
    if (T > 0) {
      if (m.afresh) {
        for (const Segment& s : G.segments) G.chains.push_back({s.from, s.to});
      } else {
        G.chains.push_back({0, T});
      }
    }
    G.first_segment = S;
    S += static_cast<int64_t>(G.segments.size());
    R += static_cast<int64_t>(G.chains.size());
    GameLosses& l = out[g];
    l.steps = T;
    l.reward = record.score().goal_progress();
    l.ce = l.actor = l.critic = torch::zeros({});
  }
  // The row seeds are this pass's only (the navigator's dropout draws from its generator after it).
  struct ClearRowSeeds {
    Navigator& navigator;
    ~ClearRowSeeds() { navigator->SetRowSeeds({}); }
  } clear_row_seeds{navigator_};
  if (R > 0) {
    // Every game's histories encoded at once, then every game's chains stepped at once; each row's
    // dropout masks from its game's seed (NavigatorImpl::SetRowSeeds), so the batch changes nothing.
    const int64_t D = NavigatorInputWidth(navigator_->sizes);
    // A game's histories share their dialogue's prefixes: the encoder runs once over each (a trie a game).
    std::vector<std::vector<int64_t>> history;
    std::vector<int64_t> group;
    std::vector<uint64_t> group_seeds, row_seeds;
    int64_t real = 1;
    for (size_t g = 0; g < games.size(); ++g) {
      const Game& G = games[g];
      group_seeds.push_back(MixSeed(seeds[g], {37}));
      for (size_t s = 0; s < G.segments.size(); ++s) {
        const std::vector<int> ids = m.vocab->EncodeHistory(G.segments[s].dialogue, G.ep->view.target, o_.history);
        std::vector<int64_t> own;
        for (int id : ids) {
          if (id == kPad) break;
          own.push_back(id);
        }
        if (own.empty()) own.push_back(kEos);
        real = std::max<int64_t>(real, static_cast<int64_t>(own.size()));
        history.push_back(std::move(own));
        group.push_back(static_cast<int64_t>(g));
        row_seeds.push_back(MixSeed(seeds[g], {39, s}));
      }
    }
    // The context runs to the longest history's last id, not the padded length (attention over padding
    // is masked either way).
    const NavigatorState encoded = navigator_->EncodeShared(history, group, real, group_seeds, row_seeds);
    // 1. The decoder's recurrence along every chain (its actions are known), a step for all chains at
    // once, collecting the states h and the critic's values; 2. the attention and the policy of every
    // step at once, laid out by segment (each over its own dialogue's context, no copies of it).
    struct Row {
      size_t game;
      Chain chain;
      int length;  // decoder steps: the chain's actions, and the state after them at an unstopped end
      uint64_t seed;
    };
    std::vector<Row> rows;
    for (size_t g = 0; g < games.size(); ++g) {
      const Game& G = games[g];
      for (size_t c = 0; c < G.chains.size(); ++c) {
        const Chain& ch = G.chains[c];
        rows.push_back({g, ch, ch.to - ch.from + (ch.to == G.T && !G.stopped ? 1 : 0), MixSeed(seeds[g], {41, c})});
      }
    }
    // Longest chains first: the rows still stepping at step j are a prefix, and the batch narrows as
    // chains end (a chain's state is not needed after it).
    std::stable_sort(rows.begin(), rows.end(), [](const Row& a, const Row& b) { return a.length > b.length; });
    std::vector<uint64_t> step_seeds;
    std::vector<int64_t> first;
    for (const Row& r : rows) {
      step_seeds.push_back(r.seed);
      first.push_back(games[r.game].first_segment + games[r.game].segment_of[r.chain.from]);
    }
    navigator_->SetRowSeeds(std::move(step_seeds));
    torch::Tensor h = encoded.h.index_select(0, torch::tensor(first, torch::kInt64));
    torch::Tensor c = encoded.c.index_select(0, torch::tensor(first, torch::kInt64));
    // Flattened over the steps, entry offset + r is row r's at the step that starts at `offset`.
    std::vector<torch::Tensor> states, values;
    std::vector<std::vector<int64_t>> at_of(games.size());  // (game, t) -> entry
    for (size_t g = 0; g < games.size(); ++g) at_of[g].assign(games[g].T + 1, -1);
    int64_t offset = 0;
    for (int j = 0; j < rows.front().length; ++j) {
      int64_t n = 0;
      while (n < R && rows[n].length > j) ++n;
      std::vector<int64_t> prev(n, kStartAction);
      torch::Tensor feature = torch::zeros({n, D});
      for (int64_t r = 0; r < n; ++r) {
        const Row& row = rows[r];
        const Game& G = games[row.game];
        const int t = row.chain.from + j;
        at_of[row.game][t] = offset + r;
        if (j > 0 || (!m.afresh && t > 0)) prev[r] = static_cast<int64_t>(G.actions[t - 1]);
        NavigatorInput(navigator_->sizes, *m.features, G.states[t], G.target_object, feature[r].data_ptr<float>());
      }
      if (n < h.size(0)) {
        h = h.slice(0, 0, n);
        c = c.slice(0, 0, n);
      }
      navigator_->Recur(h, c, torch::tensor(prev, torch::kInt64), feature);
      states.push_back(h);
      values.push_back(navigator_->Critic(h.detach()));
      offset += n;
    }
    const torch::Tensor V = torch::cat(values), all_h = torch::cat({torch::cat(states), torch::zeros({1, h.size(1)})});
    const int64_t none = all_h.size(0) - 1;  // the zero row: padding
    // Segment s's steps t in [from, to) are its row's queries.
    int J = 1;
    for (const Game& G : games) {
      for (const Segment& seg : G.segments) J = std::max(J, seg.to - seg.from);
    }
    std::vector<int64_t> query(S * J, none), teacher(S * J, -100), taken(S * J, 0);
    std::vector<std::vector<int64_t>> lp_of(games.size());  // (game, t) -> its query (segment row * J + step in it)
    torch::Tensor forward_mask = torch::zeros({S, J, kNavActions}, torch::kBool);
    for (size_t g = 0; g < games.size(); ++g) {
      const Game& G = games[g];
      for (size_t si = 0; si < G.segments.size(); ++si) {
        const Segment& seg = G.segments[si];
        const int64_t srow = G.first_segment + static_cast<int64_t>(si);
        for (int t = seg.from; t < seg.to; ++t) {
          const int64_t q = srow * J + (t - seg.from);
          lp_of[g].push_back(q);
          query[q] = at_of[g][t];
          teacher[q] = static_cast<int64_t>(TeacherAction(G.states[t], G.ep->goal.end_viewpoints, m.to_goal[G.index]));
          taken[q] = static_cast<int64_t>(G.actions[t]);
          if (G.states[t].Navigable().empty()) forward_mask[srow][t - seg.from][static_cast<int>(sim::Action::kForward)] = true;
        }
      }
    }
    std::vector<uint64_t> segment_seeds;
    for (size_t g = 0; g < games.size(); ++g) {
      for (size_t si = 0; si < games[g].segments.size(); ++si) segment_seeds.push_back(MixSeed(seeds[g], {43, si}));
    }
    navigator_->SetRowSeeds(std::move(segment_seeds));
    const torch::Tensor queries = all_h.index_select(0, torch::tensor(query, torch::kInt64)).reshape({S, J, -1});
    const torch::Tensor logits = navigator_->Attend(queries, encoded.ctx, encoded.mask).masked_fill(forward_mask, -1e9f);
    const torch::Tensor log_p = torch::log_softmax(logits, 2).reshape({S * J, kNavActions});
    const torch::Tensor CE = F::nll_loss(log_p, torch::tensor(teacher, torch::kInt64),
                                         F::NLLLossFuncOptions().ignore_index(-100).reduction(torch::kNone))
                                 .reshape({S, J});
    const torch::Tensor chosen = log_p.gather(1, torch::tensor(taken, torch::kInt64).unsqueeze(1)).squeeze(1);
    for (size_t g = 0; g < games.size(); ++g) {
      const Game& G = games[g];
      GameLosses& l = out[g];
      const int T = G.T;
      if (T == 0) continue;
      l.ce = CE.slice(0, G.first_segment, G.first_segment + static_cast<int64_t>(G.segments.size())).sum();
      const torch::Tensor lp = chosen.index_select(0, torch::tensor(lp_of[g], torch::kInt64));  // [T]
      // V(I_t) for t = 0..T: V = 0 after a stop, the critic's value of the state reached otherwise.
      const std::vector<int64_t> v_at(at_of[g].begin(), at_of[g].begin() + (G.stopped ? T : T + 1));
      torch::Tensor v = V.index_select(0, torch::tensor(v_at, torch::kInt64));
      if (G.stopped) v = torch::cat({v, torch::zeros({1})});
      {
        const torch::Tensor lp_cpu = lp.detach().contiguous();
        l.log_probs.assign(lp_cpu.data_ptr<float>(), lp_cpu.data_ptr<float>() + T);
      }
      // The goal progress of each action: the evaluator's GP at the trajectory point it reached, less the
      // one before (a turn adds a point where the navigator stands; a stop none).
      const v1::Score& score = G.record->score();
      std::vector<double> rewards(T, 0.0);
      for (int t = 0, p = 0; t < T; ++t) {
        if (G.actions[t] == sim::Action::kStop) continue;
        rewards[t] = score.gp_per_point(p + 1) - score.gp_per_point(p);
        ++p;
      }
      // k-step advantages (the paper's "k-step TD error"): A_t = r_{t+1} + ... + r_{t+k} + V(I_{t+k}) − V(I_t),
      // cut at the game's end; k = 1 is the one-step form.
      const int k = o_.td_steps > 0 ? o_.td_steps : T;
      std::vector<float> returns(T);
      std::vector<int64_t> ends(T);
      for (int t = 0; t < T; ++t) {
        const int end = std::min(T, t + k);
        double ret = 0;
        for (int i = t; i < end; ++i) ret += rewards[i];
        returns[t] = static_cast<float>(ret);
        ends[t] = end;
      }
      const torch::Tensor ret = torch::tensor(returns), v_end = v.index_select(0, torch::tensor(ends, torch::kInt64));
      const torch::Tensor v_now = v.slice(0, 0, T);
      l.actor = -((ret + v_end - v_now).detach() * lp).sum();
      // The critic's target is the bootstrapped return (V(I_{t+k}) detached: the semi-gradient); the
      // residual gradient through it let an untrained critic's values drift negative.
      l.critic = 0.5 * (ret + v_end.detach() - v_now).pow(2).sum();
    }
  }
  for (size_t g = 0; g < games.size(); ++g) {
    torch::manual_seed(MixSeed(seeds[g], {23}));  // this game's speaker dropout masks
    if (absl::Status st = SpeakerPolicyLoss(*games[g].ep, *games[g].record, out[g]); !st.ok()) return st;
  }
  return out;
}

absl::Status RmmTrainer::SpeakerPolicyLoss(const sim::Episode& ep, const v1::GameRecord& record, GameLosses& out) {
  const Impl& m = *impl_;
  const sim::Scene* scene = m.world->Find(ep.view.scan);
  // Exchange e's question and answer as the speaker saw them: the questioner's view where it was asked,
  // the guide's views along the planner path from there, each word scored after its prefix. Made once
  // an exchange: the policy gradient and the anchor read the same ones.
  std::vector<std::optional<std::array<SpeakerExample, 2>>> spoken(static_cast<size_t>(record.exchanges_size()));
  auto said = [&](int e) -> absl::StatusOr<const std::array<SpeakerExample, 2>*> {
    std::optional<std::array<SpeakerExample, 2>>& qa = spoken[static_cast<size_t>(e)];
    if (qa) return &*qa;
    const v1::Exchange& exchange = record.exchanges(e);
    if (exchange.nav_idx() >= record.trajectory_size()) {
      return absl::InternalError(absl::StrCat("game ", ep.view.id, ": exchange ", e, " after the trajectory's end"));
    }
    absl::StatusOr<sim::NavState> s = StateOf(*m.world, record.trajectory(exchange.nav_idx()));
    if (!s.ok()) return s.status();
    std::array<SpeakerExample, 2> made;
    SpeakerExample& q = made[0];
    SpeakerExample& a = made[1];
    SpeakerViews(*m.features, *scene, std::vector<int>{s->viewpoint()}, s->heading(), &q.img, &q.can);
    std::vector<int> path = sim::PlannerPath(*scene, s->viewpoint(), ep.goal.end_viewpoints);
    if (path.empty()) path.push_back(s->viewpoint());
    GuideViews(*m.features, *scene, path, s->heading(), m.answer_views, &a.img, &a.can);
    auto words = [&](SpeakerExample& x, std::vector<int64_t> prefix, const std::string& text) {
      x.words = std::move(prefix);
      x.scored_from = static_cast<int>(x.words.size());
      for (int w : m.vocab->Words(text)) x.words.push_back(w);
      x.words.push_back(kEos);
    };
    words(q, SpeakerPrefix(*m.vocab, ep.view.target, "", false), exchange.question());
    words(a, SpeakerPrefix(*m.vocab, ep.view.target, exchange.question(), true), exchange.answer());
    qa = std::move(made);
    return &*qa;
  };
  // The policy gradient: at each branched question, the chosen branch's question and answer by its
  // advantage, each utterance's mean log-probability a word; the mean over the game's branched questions.
  std::vector<const SpeakerExample*> utterances;
  std::vector<double> weights;
  for (const v1::BranchChoice& choice : record.branch_choices()) {
    if (choice.branches_size() == 0 || choice.chosen() < 0 || choice.chosen() >= choice.branches_size() ||
        choice.exchange() >= record.exchanges_size()) {
      continue;
    }
    double mean = 0;
    for (const v1::Branch& b : choice.branches()) mean += b.value();
    mean /= choice.branches_size();
    const double advantage = choice.branches(choice.chosen()).value() - mean;
    out.advantages.push_back(advantage);
    if (advantage <= 0) continue;
    absl::StatusOr<const std::array<SpeakerExample, 2>*> qa = said(choice.exchange());
    if (!qa.ok()) return qa.status();
    for (const SpeakerExample& x : **qa) {
      weights.push_back(advantage / static_cast<double>(x.words.size() - x.scored_from));
      utterances.push_back(&x);
    }
  }
  if (!utterances.empty()) {
    const torch::Tensor lp = SpeakerLogProbs(speaker_, utterances);
    out.speaker_pg = -(lp * torch::tensor(weights, torch::kDouble).to(torch::kFloat)).sum() /
                     static_cast<double>(out.advantages.size());
  }
  // The anchor: every word the speaker said in the game (the followed branch's questions and answers).
  if (m.reference && record.exchanges_size() > 0) {
    std::vector<const SpeakerExample*> dialogue;
    for (int e = 0; e < record.exchanges_size(); ++e) {
      absl::StatusOr<const std::array<SpeakerExample, 2>*> qa = said(e);
      if (!qa.ok()) return qa.status();
      for (const SpeakerExample& x : **qa) dialogue.push_back(&x);
    }
    Speaker reference = m.reference;
    out.speaker_kl = SpeakerKl(speaker_, reference, dialogue);
  }
  return absl::OkStatus();
}

absl::StatusOr<std::vector<NavExample>> RmmTrainer::Examples(const sim::Episode& ep, const v1::GameRecord& record) const {
  const sim::Scene* scene = impl_->world->Find(ep.view.scan);
  if (scene == nullptr) return absl::InvalidArgumentError(absl::StrCat("game ", ep.view.id, ": scan not in the world"));
  std::vector<NavExample> out;
  std::vector<Turn> dialogue;
  for (int e = 0; e < record.exchanges_size(); ++e) {
    const v1::Exchange& x = record.exchanges(e);
    dialogue.push_back({true, x.question()});
    dialogue.push_back({false, x.answer()});
    if (x.nav_idx() >= record.trajectory_size()) {
      return absl::InternalError(absl::StrCat("game ", ep.view.id, ": exchange ", e, " after the trajectory's end"));
    }
    absl::StatusOr<sim::NavState> at = StateOf(*impl_->world, record.trajectory(x.nav_idx()));
    if (!at.ok()) return at.status();
    const std::vector<int> ids = impl_->vocab->EncodeHistory(dialogue, ep.view.target, o_.history);
    out.push_back({absl::StrCat(ep.view.id, "@gen#", e), scene, at->viewpoint(), at->heading(), ep.goal.end_viewpoints,
                   std::vector<int64_t>(ids.begin(), ids.end()), TargetObject(ep.view.target)});
  }
  return out;
}

absl::StatusOr<RmmLog> RmmTrainer::Iterate(int iteration, int rank, int world_size,
                                           const std::function<absl::Status(std::vector<torch::Tensor>&)>& reduce) {
  if (world_size < 1 || rank < 0 || rank >= world_size || o_.batch % world_size != 0) {
    return absl::InvalidArgumentError(absl::StrCat("rank ", rank, " of ", world_size, ": the batch of ", o_.batch,
                                                   " games must split evenly over the ranks"));
  }
  const std::vector<const sim::Episode*> all = Games(iteration);
  std::vector<const sim::Episode*> mine;
  std::vector<int> index;
  for (int k = rank; k < static_cast<int>(all.size()); k += world_size) {
    mine.push_back(all[k]);
    index.push_back(k);
  }
  RmmLog log;
  log.iteration = iteration;
  log.games = static_cast<int>(mine.size());
  const auto t0 = std::chrono::steady_clock::now();
  // Each game its own seed (not the rank's share): played alike whichever rank plays it.
  std::vector<uint64_t> seeds;
  for (int k : index) seeds.push_back(GameSeed(iteration, k));
  absl::StatusOr<std::vector<v1::GameRecord>> records = Play(mine, o_.game, seeds, false);
  if (!records.ok()) return records.status();
  log.play_seconds = Seconds(t0);
  log.play_usage = last_usage_;
  const auto t1 = std::chrono::steady_clock::now();
  navigator_->train();
  speaker_->train();
  impl_->navigator_opt->zero_grad();
  impl_->speaker_opt->zero_grad();
  const double share = static_cast<double>(mine.size());
  int advantages = 0;
  const auto f0 = std::chrono::steady_clock::now();
  std::vector<const v1::GameRecord*> played;
  for (const v1::GameRecord& r : *records) played.push_back(&r);
  absl::StatusOr<std::vector<GameLosses>> losses = BatchLosses(mine, played, seeds);
  if (!losses.ok()) return losses.status();
  // The actor waits for the critic: its first critic_warmup iterations learn the values only.
  const double actor = iteration > o_.critic_warmup ? o_.weights.actor : 0.0;
  torch::Tensor total = torch::zeros({});
  for (size_t g = 0; g < mine.size(); ++g) {
    const GameLosses& l = (*losses)[g];
    torch::Tensor game = o_.weights.ce * l.ce + actor * l.actor + o_.weights.critic * l.critic;
    log.ce += l.ce.item<double>() / share;
    log.actor += l.actor.item<double>() / share;
    log.critic += l.critic.item<double>() / share;
    log.reward += l.reward / share;
    log.steps += l.steps;
    for (double a : l.advantages) {
      log.advantage += a;
      ++advantages;
    }
    if (o_.train_speaker) {
      if (o_.weights.speaker_ce != 0) {
        std::mt19937_64 rng(MixSeed(seeds[g], {29}));
        torch::manual_seed(MixSeed(seeds[g], {31}));  // this game's speaker CE dropout masks
        std::vector<const SpeakerExample*> batch;
        for (int k = 0; k < o_.speaker_examples; ++k) {
          batch.push_back(&impl_->speaker_examples[rng() % impl_->speaker_examples.size()]);
        }
        const torch::Tensor ce = SpeakerLoss(speaker_, batch);
        game = game + o_.weights.speaker_ce * ce;
        log.speaker_ce += ce.item<double>() / share;
      }
      if (l.speaker_pg.defined() && o_.weights.speaker_pg != 0) {
        game = game + o_.weights.speaker_pg * l.speaker_pg;
        log.speaker_pg += l.speaker_pg.item<double>() / share;
      }
      if (l.speaker_kl.defined()) {
        game = game + o_.weights.speaker_kl * l.speaker_kl;
        log.speaker_kl += l.speaker_kl.item<double>() / share;
      }
    }
    log.loss += game.item<double>() / share;
    total = total + game;
  }
  log.forward_seconds = Seconds(f0);
  const auto b0 = std::chrono::steady_clock::now();
  (total / share).backward();
  log.backward_seconds = Seconds(b0);
  if (advantages > 0) log.advantage /= advantages;
  std::vector<torch::Tensor> grads;
  if (reduce) {
    for (torch::Tensor& p : Parameters()) {
      if (!p.grad().defined()) p.mutable_grad() = torch::zeros_like(p);
      grads.push_back(p.grad());
    }
    if (absl::Status st = reduce(grads); !st.ok()) return st;
  }
  impl_->navigator_opt->step();
  if (o_.train_speaker) {
    torch::nn::utils::clip_grad_norm_(speaker_->parameters(), 40.0);
    impl_->speaker_opt->step();
  }
  log.learn_seconds = Seconds(t1);
  log.games_per_second = log.games / std::max(1e-9, Seconds(t0));
  return log;
}

absl::StatusOr<double> RmmTrainer::Validate() {
  absl::StatusOr<Validation> v = ValidateAll();
  if (!v.ok()) return v.status();
  return v->gp;
}

void RmmTrainer::SetLanguageValidation(LanguageValidation language) { impl_->language = std::move(language); }

absl::StatusOr<RmmTrainer::Validation> RmmTrainer::ValidateAll() {
  std::vector<const sim::Episode*> games;
  for (const sim::Episode& ep : impl_->val) {
    if (o_.val_games > 0 && static_cast<int>(games.size()) >= o_.val_games) break;
    games.push_back(&ep);
  }
  if (games.empty()) return absl::FailedPreconditionError("validation: no games");
  v1::GameOptions options = o_.game;
  options.set_branches(1);
  options.set_rollouts(1);
  std::vector<uint64_t> seeds;
  for (size_t k = 0; k < games.size(); ++k) seeds.push_back(MixSeed(o_.seed, {31, k}));
  absl::StatusOr<std::vector<v1::GameRecord>> records = Play(games, options, seeds, true);
  if (!records.ok()) return records.status();
  Validation v;
  const LanguageValidation& lv = impl_->language;
  // The games' own dialogue: every question and answer the pair said, and how many differ within a game.
  std::vector<std::vector<std::string>> said;
  double distinct_answers = 0, distinct_questions = 0;
  int talked = 0;
  for (const v1::GameRecord& r : *records) {
    v.gp += r.score().goal_progress();
    absl::flat_hash_set<std::string> answers, questions;
    for (const v1::Exchange& x : r.exchanges()) {
      said.push_back(sim::SplitSentence(x.question()));
      said.push_back(sim::SplitSentence(x.answer()));
      questions.insert(x.question());
      answers.insert(x.answer());
    }
    if (r.exchanges_size() > 0) {
      distinct_answers += static_cast<double>(answers.size()) / r.exchanges_size();
      distinct_questions += static_cast<double>(questions.size()) / r.exchanges_size();
      ++talked;
    }
  }
  v.gp /= static_cast<double>(records->size());
  const sim::LanguageScores games_said = sim::ScoreLanguage(said, said, lv.rooms);  // variety only
  v.language = {{"val_vocabulary", games_said.vocabulary},
                {"val_distinct_1", games_said.distinct_1},
                {"val_distinct_2", games_said.distinct_2},
                {"val_distinct_answers_a_game", talked ? distinct_answers / talked : 0},
                {"val_distinct_questions_a_game", talked ? distinct_questions / talked : 0}};
  if (!lv.identical.empty()) {
    const SpeakerBleuResult b = SpeakerBleu(speaker_, *impl_->vocab, lv.identical, 40, lv.rooms);
    v.language.insert(v.language.end(),
                      {{"val_bleu_answers", 100 * b.answers},
                       {"val_bleu_questions", 100 * b.questions},
                       {"val_direction_accuracy", b.answer_scores.direction_accuracy},
                       {"val_room_accuracy", b.answer_scores.room_accuracy},
                       {"val_exact_answers", b.answer_scores.exact_match},
                       {"val_identical_vocabulary", b.answer_scores.vocabulary + b.question_scores.vocabulary}});
  }
  if (!lv.human.empty()) {
    const SpeakerBleuResult b = SpeakerBleu(speaker_, *impl_->vocab, lv.human, 40, lv.rooms);
    v.language.insert(v.language.end(),
                      {{"val_human_bleu_answers", 100 * b.answers}, {"val_human_bleu_questions", 100 * b.questions}});
  }
  return v;
}

namespace {

const char* const kState = "rmm.json";

}  // namespace

absl::Status RmmTrainer::Save(int iteration) {
  if (o_.out.empty()) return absl::OkStatus();
  const fs::path out(o_.out), tmp = o_.out + absl::StrCat(".rmm-tmp-", ::getpid()), old = o_.out + absl::StrCat(".rmm-old-", ::getpid());
  std::error_code ec;
  fs::remove_all(tmp, ec);
  Manifest nav = impl_->navigator_manifest;
  nav.iterations = iteration;
  nav.seed = o_.seed;
  nav.history = std::string(HistoryName(o_.history));
  nav.data = o_.data_description;
  nav.commit.clear();
  if (absl::Status st = SaveCheckpoint(tmp.string(), *navigator_, impl_->navigator_opt.get(), *impl_->vocab, nav); !st.ok()) {
    return st;
  }
  Manifest spk = impl_->speaker_manifest;
  spk.iterations = iteration;
  spk.seed = o_.seed;
  spk.data = o_.data_description;
  spk.commit.clear();
  if (absl::Status st = SaveCheckpoint((tmp / "speaker").string(), *speaker_, impl_->speaker_opt.get(), *impl_->vocab, spk);
      !st.ok()) {
    return st;
  }
  if (impl_->reference) {  // the anchor, so that a resumed run is anchored where this one was
    Manifest anchor = impl_->speaker_manifest;
    anchor.iterations = 0;
    anchor.commit.clear();
    if (absl::Status st = SaveCheckpoint((tmp / "anchor").string(), *impl_->reference, nullptr, *impl_->vocab, anchor);
        !st.ok()) {
      return st;
    }
  }
  const nlohmann::json state = {{"iteration", iteration},
                                {"seed", o_.seed},
                                {"batch", o_.batch},
                                {"branches", o_.game.branches()},
                                {"history", std::string(HistoryName(o_.history))},
                                {"weights", {{"ce", o_.weights.ce}, {"actor", o_.weights.actor}, {"critic", o_.weights.critic},
                                             {"speaker_ce", o_.weights.speaker_ce}, {"speaker_pg", o_.weights.speaker_pg},
                                             {"speaker_kl", o_.weights.speaker_kl}}},
                                {"train_speaker", o_.train_speaker},
                                {"navigator_init", impl_->navigator_manifest.init},
                                {"speaker_init", impl_->speaker_manifest.init}};
  if (absl::Status st = sim::WriteFileAtomically((tmp / kState).string(), state.dump(1)); !st.ok()) return st;
  // Files beside the checkpoint (the progress log, the curve) move with it.
  if (fs::is_directory(out)) {
    for (const fs::directory_entry& e : fs::directory_iterator(out, ec)) {
      if (e.is_regular_file() && !fs::exists(tmp / e.path().filename())) fs::copy_file(e.path(), tmp / e.path().filename(), ec);
    }
    fs::rename(out, old, ec);
  }
  if (!ec) fs::rename(tmp, out, ec);
  if (ec) return absl::PermissionDeniedError(absl::StrCat(o_.out, ": cannot move the checkpoint in place: ", ec.message()));
  fs::remove_all(old, ec);
  return absl::OkStatus();
}

absl::StatusOr<int> RmmTrainer::Restore() {
  const std::string path = o_.out + "/" + kState;
  if (o_.out.empty() || !fs::exists(path)) return 0;
  absl::StatusOr<std::string> text = sim::json::ReadFile(path);
  if (!text.ok()) return text.status();
  const nlohmann::json j = nlohmann::json::parse(*text, nullptr, false);
  if (j.is_discarded() || !j.is_object() || !j.contains("iteration") || !j["iteration"].is_number_integer()) {
    return absl::InvalidArgumentError(absl::StrCat(path, ": not an RMM trainer's state (no iteration)"));
  }
  if (j.value("seed", uint64_t{0}) != o_.seed || j.value("batch", 0) != o_.batch ||
      j.value("branches", 0) != o_.game.branches() || j.value("history", "") != HistoryName(o_.history)) {
    return absl::FailedPreconditionError(absl::StrCat(
        path, ": the run was started with seed ", j.value("seed", uint64_t{0}), ", batch ", j.value("batch", 0), ", branches ",
        j.value("branches", 0), ", history ", j.value("history", ""), "; resume it with the same"));
  }
  // The run's models are of this trainer's make: their sizes and the navigator's inputs.
  for (const auto& [dir, sizes] : {std::pair{o_.out, navigator_->sizes}, std::pair{o_.out + "/speaker", speaker_->sizes}}) {
    absl::StatusOr<Manifest> m = ReadManifest(dir);
    if (!m.ok()) return m.status();
    if (m->sizes.hidden != sizes.hidden || m->sizes.target_cue != sizes.target_cue) {
      auto make = [](const ModelSizes& s) {
        return absl::StrCat("hidden size ", s.hidden, s.target_cue ? ", with" : ", without", " the target cue");
      };
      return absl::FailedPreconditionError(absl::StrCat(dir, ": the run's ", m->kind, " has ", make(m->sizes),
                                                        "; this one ", make(sizes), ": resume it with the same checkpoints"));
    }
  }
  if (absl::Status st = LoadWeights(o_.out, *navigator_, impl_->navigator_opt.get()); !st.ok()) return st;
  if (absl::Status st = LoadWeights(o_.out + "/speaker", *speaker_, impl_->speaker_opt.get()); !st.ok()) return st;
  // The anchor the run started with (a run started without one anchors to the speaker it was given now).
  if (impl_->reference && fs::exists(o_.out + "/anchor/model.pt")) {
    if (absl::Status st = LoadWeights(o_.out + "/anchor", *impl_->reference); !st.ok()) return st;
    impl_->reference->eval();
  }
  return j["iteration"].get<int>();
}

absl::Status RmmTrainer::Run(const std::function<void(const RmmLog&)>& log, DataParallel* dp) {
  int start = 0;
  if (o_.resume) {
    absl::StatusOr<int> restored = Restore();
    if (!restored.ok()) return restored.status();
    start = *restored;
  }
  const int rank = dp != nullptr ? dp->rank() : 0, world_size = dp != nullptr ? dp->world_size() : 1;
  if (dp != nullptr) {
    // Every rank from rank 0's weights and iteration.
    std::vector<torch::Tensor> state = Parameters();
    torch::Tensor at = torch::full({1}, static_cast<float>(start));
    state.push_back(at);
    if (absl::Status st = dp->Broadcast(state); !st.ok()) return st;
    if (at.item<float>() != static_cast<float>(start)) {
      return absl::FailedPreconditionError(absl::StrCat("rank ", rank, " resumed at iteration ", start, ", rank 0 at ",
                                                        at.item<float>(), ": the ranks must share --out"));
    }
  }
  // The progress log keeps the lines of the iterations the checkpoint holds.
  const std::string progress = o_.out.empty() || rank != 0 ? "" : o_.out + "/progress.jsonl";
  if (!progress.empty()) {
    std::string kept;
    std::ifstream in(progress);
    for (std::string line; std::getline(in, line);) {
      const nlohmann::json j = nlohmann::json::parse(line, nullptr, false);
      if (!j.is_discarded() && j.value("iteration", 0) <= start) kept += line + "\n";
    }
    std::error_code ec;
    fs::create_directories(o_.out, ec);
    if (absl::Status st = sim::WriteFileAtomically(progress, kept); !st.ok()) return st;
  }
  if (start == 0 && rank == 0 && o_.val_every > 0 && !impl_->val.empty() && !progress.empty()) {
    // Where the run starts from: the pretrained pair's validation GP, as iteration 0.
    absl::StatusOr<Validation> v = ValidateAll();
    if (!v.ok()) return v.status();
    nlohmann::json line = {{"iteration", 0}, {"val_gp", v->gp}};
    for (const auto& [name, value] : v->language) line[name] = value;
    std::ofstream(progress, std::ios::app) << line.dump() << "\n";
  }
  for (int it = start + 1; it <= o_.iterations; ++it) {
    std::function<absl::Status(std::vector<torch::Tensor>&)> reduce;
    if (dp != nullptr) reduce = [dp](std::vector<torch::Tensor>& grads) { return dp->Average(grads); };
    absl::StatusOr<RmmLog> l = Iterate(it, rank, world_size, reduce);
    if (!l.ok()) return absl::Status(l.status().code(), absl::StrCat("iteration ", it, ": ", l.status().message()));
    if (rank == 0 && o_.val_every > 0 && !impl_->val.empty() && (it % o_.val_every == 0 || it == o_.iterations)) {
      absl::StatusOr<Validation> v = ValidateAll();
      if (!v.ok()) return v.status();
      l->val_gp = v->gp;
      l->val_language = v->language;
    }
    if (!progress.empty()) {
      std::ofstream(progress, std::ios::app) << l->Json() << "\n";
    }
    if (log) log(*l);
    if (rank == 0 && (it % o_.checkpoint_every == 0 || it == o_.iterations)) {
      if (absl::Status st = Save(it); !st.ok()) return st;
    }
  }
  return absl::OkStatus();
}

}  // namespace navchat::agents
