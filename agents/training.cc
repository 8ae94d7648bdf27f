#include "agents/training.h"

#include <algorithm>
#include <chrono>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <numeric>
#include <optional>
#include <random>
#include <stdexcept>

#include "absl/strings/str_cat.h"
#include "agents/registry.h"
#include "agents/speaker_batcher.h"
#include "agents/teacher.h"
#include "nlohmann/json.hpp"
#include "simulator/bleu.h"
#include "simulator/catalogue.h"
#include "simulator/json_util.h"
#include "simulator/metrics.h"
#include "simulator/planner.h"

namespace navchat::agents {

// BuildCommit(): registry.h (build_info.cc)
namespace {

namespace F = torch::nn::functional;
constexpr int64_t kIgnore = -100;
using sim::HeadingTo;


// The 36 x D row of a viewpoint, or an error naming it.
absl::StatusOr<std::span<const float>> Row(const sim::FeatureStore& features, const sim::Scene& scene, int v) {
  return features.Get(scene.scan(), scene.viewpoint(v).id);
}

std::vector<float> View(std::span<const float> row, int view, int dim) {
  return std::vector<float>(row.begin() + static_cast<size_t>(view) * dim, row.begin() + static_cast<size_t>(view + 1) * dim);
}

}  // namespace

int TargetObject(absl::string_view target) { return sim::ObjectIndex(target); }

absl::Status CheckTargetCue(const ModelSizes& sizes, const sim::FeatureStore& features) {
  if (!sizes.target_cue || features.kind() == "semantic") return absl::OkStatus();
  return absl::InvalidArgumentError(absl::StrCat("the target cue reads the semantic features' object fields; these are ",
                                                 features.kind(), " features"));
}

void NavigatorInput(const ModelSizes& sizes, const sim::FeatureStore& features, const sim::NavState& s,
                    int target_object, float* out) {
  const int64_t D = features.dim();
  absl::StatusOr<std::span<const float>> row = Row(features, s.scene(), s.viewpoint());
  if (row.ok()) {
    std::memcpy(out, row->data() + static_cast<size_t>(s.view_index()) * D, D * sizeof(float));
  } else {
    std::memset(out, 0, D * sizeof(float));
  }
  if (!sizes.target_cue) return;
  float* cue = out + D;
  std::fill(cue, cue + kTargetCue, 0.0f);
  const int field = sim::Semantic().objects + target_object;
  if (!row.ok() || target_object < 0 || field >= D) return;
  auto at = [&](int view) { return (*row)[static_cast<size_t>(view) * D + field]; };
  float least = at(sim::ViewIndex(0, 1)), most = least;
  for (int h = 1; h < sim::kHeadingSteps; ++h) {
    least = std::min(least, at(sim::ViewIndex(h, 1)));
    most = std::max(most, at(sim::ViewIndex(h, 1)));
  }
  cue[0] = least;
  cue[1] = at(s.view_index());
  cue[2] = most;
}

std::vector<Turn> EpisodeDialogue(const sim::Episode& episode) {
  const std::vector<sim::DialogTurn>& turns =
      episode.view.history.empty() ? episode.goal.reference_dialog : episode.view.history;
  std::vector<Turn> out;
  for (const sim::DialogTurn& t : turns) out.push_back({t.speaker == sim::Speaker::kNavigator, t.message});
  return out;
}

Vocab BuildVocab(const std::vector<sim::Episode>& episodes, int min_count) {
  std::vector<std::string> messages, targets;
  for (const sim::Episode& ep : episodes) {
    for (const Turn& t : EpisodeDialogue(ep)) messages.push_back(t.text);
    targets.push_back(ep.view.target);
  }
  return Vocab::Build(messages, targets, min_count);
}

namespace {

// Where the dialogue's turns were said: NDH's nav_history, a game's recorded path; at least the start.
std::vector<int> DialoguePath(const sim::Episode& ep) {
  std::vector<int> path = ep.view.history.empty() ? ep.goal.player_path : ep.view.nav_history;
  if (path.empty()) path = {ep.view.start_viewpoint};
  return path;
}

// The viewpoint and heading at which a turn was said: the turn's nav_idx along the path, facing along
// the hop that led there (the start heading at the path's first node).
std::pair<int, double> SaidAt(const sim::Scene& scene, const sim::Episode& ep, const std::vector<int>& path,
                              const sim::DialogTurn& turn) {
  const int at_index = std::clamp(turn.nav_idx, 0, static_cast<int>(path.size()) - 1);
  const int at = path[at_index];
  return {at, at_index == 0 ? ep.view.start_heading : HeadingTo(scene, path[at_index - 1], at)};
}

}  // namespace

absl::StatusOr<ExampleStarts> ParseExampleStarts(absl::string_view name) {
  if (name == "exchange") return ExampleStarts::kExchange;
  if (name == "game") return ExampleStarts::kGame;
  return absl::InvalidArgumentError(absl::StrCat("examples '", name, "': expected exchange or game"));
}

absl::string_view ExampleStartsName(ExampleStarts starts) {
  return starts == ExampleStarts::kExchange ? "exchange" : "game";
}

std::vector<NavExample> NavigatorExamples(const std::vector<sim::Episode>& episodes, const sim::World& world,
                                          const Vocab& vocab, History history, ExampleStarts starts,
                                          sim::GoalKind ndh_goal) {
  std::vector<NavExample> out;
  // The teacher's goal: the room, or for an NDH instance with its paths the end of the one asked for.
  auto goal_of = [&](const sim::Episode& ep) -> std::vector<int> {
    if (ndh_goal == sim::GoalKind::kEndViewpoints || ep.view.kind != sim::EpisodeKind::kNdh ||
        ep.goal.planner_path.empty() || ep.goal.player_path.empty()) {
      return ep.goal.end_viewpoints;
    }
    const std::vector<int>& path = ndh_goal == sim::GoalKind::kPlannerPathEnd  ? ep.goal.planner_path
                                   : ndh_goal == sim::GoalKind::kPlayerPathEnd ? ep.goal.player_path
                                                                               : sim::TrustedPath(ep);
    return {path.back()};
  };
  auto add = [&](const sim::Episode& ep, const sim::Scene* scene, std::span<const Turn> turns, int start,
                 double heading, std::string id) {
    const std::vector<int> ids = vocab.EncodeHistory(turns, ep.view.target, history);
    out.push_back({std::move(id), scene, start, heading, goal_of(ep), std::vector<int64_t>(ids.begin(), ids.end()),
                   TargetObject(ep.view.target)});
  };
  for (const sim::Episode& ep : episodes) {
    const sim::Scene* scene = world.Find(ep.view.scan);
    if (scene == nullptr || ep.goal.end_viewpoints.empty()) continue;
    const std::vector<Turn> dialogue = EpisodeDialogue(ep);
    // An NDH instance is one exchange already: its history, from its start.
    if (starts == ExampleStarts::kGame || !ep.view.history.empty()) {
      add(ep, scene, dialogue, ep.view.start_viewpoint, ep.view.start_heading, ep.view.id);
      continue;
    }
    const std::vector<sim::DialogTurn>& turns = ep.goal.reference_dialog;
    const std::vector<int> path = DialoguePath(ep);
    int exchanges = 0;
    for (size_t k = 0; k + 1 < turns.size(); ++k) {
      if (turns[k].speaker != sim::Speaker::kNavigator || turns[k + 1].speaker != sim::Speaker::kGuide) continue;
      const auto [at, heading] = SaidAt(*scene, ep, path, turns[k]);
      add(ep, scene, std::span<const Turn>(dialogue).first(k + 2), at, heading, absl::StrCat(ep.view.id, "#", exchanges++));
    }
    if (exchanges == 0) add(ep, scene, {}, ep.view.start_viewpoint, ep.view.start_heading, ep.view.id);
  }
  return out;
}

absl::StatusOr<Feedback> ParseFeedback(absl::string_view name) {
  if (name == "teacher") return Feedback::kTeacher;
  if (name == "sample") return Feedback::kSample;
  if (name == "argmax") return Feedback::kArgmax;
  return absl::InvalidArgumentError(absl::StrCat("feedback '", name, "': expected teacher, sample or argmax"));
}

RolloutResult Rollout(Navigator& model, const sim::FeatureStore& features, const std::vector<const NavExample*>& batch,
                      Feedback feedback, int max_steps, bool with_loss, torch::Generator* rng) {
  const int64_t B = static_cast<int64_t>(batch.size());
  const int64_t D = NavigatorInputWidth(model->sizes);
  RolloutResult r;
  std::vector<sim::NavState> states;
  torch::Tensor history = torch::empty({B, kHistoryLength}, torch::kInt64);
  for (int64_t b = 0; b < B; ++b) {
    states.push_back(sim::NavState::Start(batch[b]->scene, batch[b]->start, batch[b]->heading).value());
    std::memcpy(history[b].data_ptr<int64_t>(), batch[b]->history.data(), kHistoryLength * sizeof(int64_t));
    r.trajectories.push_back({batch[b]->start});
    r.actions.emplace_back();
  }
  NavigatorState st = model->Encode(history);
  torch::Tensor prev = torch::full({B}, kStartAction, torch::kInt64);
  std::vector<bool> ended(B, false);
  const bool need_teacher = with_loss || feedback == Feedback::kTeacher;
  std::vector<std::vector<double>> to_goal(B);
  if (need_teacher) {
    for (int64_t b = 0; b < B; ++b) to_goal[b] = sim::ForwardDistances(*batch[b]->scene, batch[b]->goal);
  }
  r.loss = torch::zeros({});
  std::vector<int64_t> teacher(B);
  for (int t = 0; t < max_steps; ++t) {
    if (std::all_of(ended.begin(), ended.end(), [](bool e) { return e; })) break;
    // Fresh tensors each step: autograd keeps the earlier ones.
    torch::Tensor feature = torch::zeros({B, D});
    torch::Tensor forward_mask = torch::zeros({B, kNavActions}, torch::kBool);
    for (int64_t b = 0; b < B; ++b) {
      teacher[b] = kIgnore;
      if (ended[b]) continue;
      const sim::NavState& s = states[b];
      NavigatorInput(model->sizes, features, s, batch[b]->target_object, feature[b].data_ptr<float>());
      if (s.Navigable().empty()) forward_mask[b][static_cast<int>(sim::Action::kForward)] = true;
      if (need_teacher) teacher[b] = static_cast<int64_t>(TeacherAction(s, batch[b]->goal, to_goal[b]));
    }
    torch::Tensor logits = model->Step(st, prev, feature).masked_fill(forward_mask, -1e9f);
    const torch::Tensor target = torch::tensor(teacher, torch::kInt64);
    if (with_loss) {
      r.loss = r.loss + F::cross_entropy(logits, target, F::CrossEntropyFuncOptions().ignore_index(kIgnore).reduction(torch::kSum)) / B;
    }
    torch::Tensor chosen;
    switch (feedback) {
      case Feedback::kTeacher: chosen = target.clamp_min(0); break;
      case Feedback::kArgmax: chosen = logits.argmax(1); break;
      case Feedback::kSample: {
        const torch::Tensor p = torch::softmax(logits.detach(), 1);
        chosen = rng != nullptr ? torch::multinomial(p, 1, false, *rng).squeeze(1) : torch::multinomial(p, 1).squeeze(1);
        break;
      }
    }
    const auto* a = chosen.data_ptr<int64_t>();
    for (int64_t b = 0; b < B; ++b) {
      if (ended[b]) continue;
      const sim::Action action = static_cast<sim::Action>(a[b]);
      if (!states[b].Apply(action).ok()) continue;  // forward with nothing in view is masked; never here
      r.actions[b].push_back(action);
      if (action == sim::Action::kStop) {
        ended[b] = true;
      } else {
        r.trajectories[b].push_back(states[b].viewpoint());
      }
    }
    prev = chosen.clone();
    r.steps = t + 1;
  }
  return r;
}

std::vector<int64_t> SpeakerPrefix(const Vocab& vocab, absl::string_view target, absl::string_view question, bool guide) {
  std::vector<int64_t> ids = {vocab.bos(), kTar};
  for (int w : vocab.Words(target)) ids.push_back(w);
  if (guide) {
    ids.push_back(kNav);
    for (int w : vocab.Words(question)) ids.push_back(w);
  }
  ids.push_back(guide ? kOra : kNav);
  return ids;
}

void SpeakerViews(const sim::FeatureStore& features, const sim::Scene& scene, std::span<const int> path, double heading,
                  std::vector<std::vector<float>>* img, std::vector<std::vector<float>>* can) {
  const int D = features.dim();
  img->clear();
  can->clear();
  for (size_t k = 0; k < path.size(); ++k) {
    const double h = k + 1 < path.size() ? HeadingTo(scene, path[k], path[k + 1]) : heading;
    const int view = sim::ViewIndex(sim::HeadingStep(h), 1);
    absl::StatusOr<std::span<const float>> row = Row(features, scene, path[k]);
    img->push_back(row.ok() ? View(*row, view, D) : std::vector<float>(D, 0.0f));
    if (k + 1 < path.size()) {
      const double h2 = k + 2 < path.size() ? HeadingTo(scene, path[k + 1], path[k + 2]) : h;
      absl::StatusOr<std::span<const float>> next = Row(features, scene, path[k + 1]);
      can->push_back(next.ok() ? View(*next, sim::ViewIndex(sim::HeadingStep(h2), 1), D) : std::vector<float>(D, 0.0f));
    } else {
      can->push_back(std::vector<float>(D, 0.0f));
    }
  }
}

absl::StatusOr<AnswerViews> ParseAnswerViews(absl::string_view name) {
  if (name.empty() || name == "path") return AnswerViews::kPath;
  if (name == "navigator+path") return AnswerViews::kNavigatorThenPath;
  if (name == "relative") return AnswerViews::kRelative;
  return absl::InvalidArgumentError(absl::StrCat("answer views '", name, "': expected path, navigator+path or relative"));
}

std::string AnswerViewsName(AnswerViews views) {
  switch (views) {
    case AnswerViews::kPath: return "path";
    case AnswerViews::kNavigatorThenPath: return "navigator+path";
    case AnswerViews::kRelative: return "relative";
  }
  return "path";
}

absl::Status CheckAnswerViews(AnswerViews views, const sim::FeatureStore& features) {
  if (views != AnswerViews::kRelative || features.kind() == "semantic") return absl::OkStatus();
  return absl::InvalidArgumentError(absl::StrCat("answer views 'relative' turn the semantic features' headings; these are ",
                                                 features.kind(), " features"));
}

absl::StatusOr<AnswerViews> CheckpointAnswerViews(const std::string& dir, const Manifest& m,
                                                  const sim::FeatureStore* features) {
  absl::StatusOr<AnswerViews> views = ParseAnswerViews(m.answer_views);
  absl::Status st = views.ok() && features != nullptr ? CheckAnswerViews(*views, *features) : views.status();
  if (!st.ok()) return absl::InvalidArgumentError(absl::StrCat(dir, "/manifest.json: ", st.message()));
  return views;
}

void GuideViews(const sim::FeatureStore& features, const sim::Scene& scene, std::span<const int> path, double heading,
                AnswerViews views, std::vector<std::vector<float>>* img, std::vector<std::vector<float>>* can) {
  SpeakerViews(features, scene, path, heading, img, can);
  if (views == AnswerViews::kPath || path.empty()) return;
  const int D = features.dim();
  absl::StatusOr<std::span<const float>> row = Row(features, scene, path[0]);
  std::vector<float> facing = row.ok() ? View(*row, sim::ViewIndex(sim::HeadingStep(heading), 1), D) : std::vector<float>(D, 0.0f);
  // Where the navigator faces, beside the view toward the next node (the path's first element's own).
  img->insert(img->begin(), std::move(facing));
  can->insert(can->begin(), (*img)[1]);
  if (views != AnswerViews::kRelative) return;
  // sin and cos of each view's heading h become those of h - heading (a missing view, all zeros, stays so).
  const int a = sim::Semantic().angles;
  const float s = static_cast<float>(std::sin(heading)), c = static_cast<float>(std::cos(heading));
  for (std::vector<std::vector<float>>* views_of : {img, can}) {
    for (std::vector<float>& f : *views_of) {
      const float sin_h = f[a], cos_h = f[a + 1];
      f[a] = sin_h * c - cos_h * s;
      f[a + 1] = cos_h * c + sin_h * s;
    }
  }
}

absl::StatusOr<std::vector<SpeakerExample>> SpeakerExamples(const std::vector<sim::Episode>& episodes,
                                                            const sim::World& world, const sim::FeatureStore& features,
                                                            const Vocab& vocab, AnswerViews answer_views) {
  std::vector<SpeakerExample> out;
  for (const sim::Episode& ep : episodes) {
    const sim::Scene* scene = world.Find(ep.view.scan);
    if (scene == nullptr) continue;
    const std::vector<sim::DialogTurn>& turns = ep.view.history.empty() ? ep.goal.reference_dialog : ep.view.history;
    const std::vector<int> path = DialoguePath(ep);
    for (size_t k = 0; k + 1 < turns.size(); ++k) {
      if (turns[k].speaker != sim::Speaker::kNavigator || turns[k + 1].speaker != sim::Speaker::kGuide) continue;
      const auto [at, heading] = SaidAt(*scene, ep, path, turns[k]);
      SpeakerExample q;
      q.question = true;
      SpeakerViews(features, *scene, std::vector<int>{at}, heading, &q.img, &q.can);
      q.words = SpeakerPrefix(vocab, ep.view.target, "", false);
      q.scored_from = static_cast<int>(q.words.size());
      for (int w : vocab.Words(turns[k].message)) q.words.push_back(w);
      q.words.push_back(kEos);
      q.reference = turns[k].message;
      SpeakerExample a;
      GuideViews(features, *scene, sim::PlannerPath(*scene, at, ep.goal.end_viewpoints), heading, answer_views, &a.img,
                 &a.can);
      a.words = SpeakerPrefix(vocab, ep.view.target, turns[k].message, true);
      a.scored_from = static_cast<int>(a.words.size());
      for (int w : vocab.Words(turns[k + 1].message)) a.words.push_back(w);
      a.words.push_back(kEos);
      a.reference = turns[k + 1].message;
      out.push_back(std::move(q));
      out.push_back(std::move(a));
    }
  }
  if (out.empty()) return absl::InvalidArgumentError("speaker data: no question-answer pairs in the episodes");
  return out;
}

namespace {

struct SpeakerBatch {
  torch::Tensor img, can, lengths, words, scored;
};

SpeakerBatch Pack(const std::vector<const SpeakerExample*>& batch, int64_t D) {
  const int64_t B = static_cast<int64_t>(batch.size());
  int64_t T = 1, W = 2;
  for (const SpeakerExample* e : batch) {
    T = std::max<int64_t>(T, static_cast<int64_t>(e->img.size()));
    W = std::max<int64_t>(W, static_cast<int64_t>(e->words.size()));
  }
  SpeakerBatch p{torch::zeros({B, T, D}), torch::zeros({B, T, D}), torch::zeros({B}, torch::kInt64),
                 torch::zeros({B, W}, torch::kInt64), torch::zeros({B, W - 1}, torch::kBool)};
  for (int64_t b = 0; b < B; ++b) {
    const SpeakerExample& e = *batch[b];
    for (size_t t = 0; t < e.img.size(); ++t) {
      std::memcpy(p.img[b][t].data_ptr<float>(), e.img[t].data(), D * sizeof(float));
      std::memcpy(p.can[b][t].data_ptr<float>(), e.can[t].data(), D * sizeof(float));
    }
    p.lengths[b] = static_cast<int64_t>(e.img.size());
    for (size_t w = 0; w < e.words.size(); ++w) {
      p.words[b][w] = e.words[w];
      if (w >= static_cast<size_t>(e.scored_from)) p.scored[b][w - 1] = true;  // predicting word w from w-1
    }
  }
  return p;
}

}  // namespace

namespace {

// The CE of every next-word prediction [B, W-1] and which of them are scored.
std::pair<torch::Tensor, torch::Tensor> SpeakerWordLosses(Speaker& model, const std::vector<const SpeakerExample*>& batch) {
  SpeakerBatch p = Pack(batch, model->sizes.feature);
  auto [ctx, mask] = model->Encode(p.img, p.can, p.lengths);
  const torch::Tensor logits = model->Decode(p.words, ctx, mask);  // [B, W, V]
  const int64_t B = p.words.size(0), W = p.words.size(1);
  const torch::Tensor pred = logits.slice(1, 0, W - 1).reshape({-1, model->sizes.vocab});
  const torch::Tensor gold = p.words.slice(1, 1, W).reshape({-1});
  const torch::Tensor ce = F::cross_entropy(pred, gold, F::CrossEntropyFuncOptions().reduction(torch::kNone));
  return {ce.reshape({B, W - 1}), p.scored.to(torch::kFloat)};
}

}  // namespace

torch::Tensor SpeakerLoss(Speaker& model, const std::vector<const SpeakerExample*>& batch) {
  auto [ce, m] = SpeakerWordLosses(model, batch);
  return (ce * m).sum() / m.sum().clamp_min(1);
}

torch::Tensor SpeakerLogProbs(Speaker& model, const std::vector<const SpeakerExample*>& batch) {
  auto [ce, m] = SpeakerWordLosses(model, batch);
  return -(ce * m).sum(1);
}

torch::Tensor SpeakerKl(Speaker& model, Speaker& reference, const std::vector<const SpeakerExample*>& batch) {
  SpeakerBatch p = Pack(batch, model->sizes.feature);
  const int64_t W = p.words.size(1);
  auto next_word = [&](Speaker& m) {  // log p(next word) at every position [B, W-1, V]
    auto [ctx, mask] = m->Encode(p.img, p.can, p.lengths);
    return F::log_softmax(m->Decode(p.words, ctx, mask).slice(1, 0, W - 1), -1);
  };
  torch::Tensor ref;
  {
    torch::NoGradGuard no_grad;
    const bool was_training = reference->is_training();
    reference->eval();  // the anchor is the pretrained distribution itself, not a dropout sample of it
    ref = next_word(reference);
    reference->train(was_training);
  }
  // The speaker as it speaks (eval mode: games are played without dropout), so that the figure is its
  // drift alone — 0 at the start — and not the noise of a dropout mask.
  const bool was_training = model->is_training();
  model->eval();
  const torch::Tensor lp = next_word(model);
  model->train(was_training);
  const torch::Tensor kl = (lp.exp() * (lp - ref)).sum(-1);  // [B, W-1]
  const torch::Tensor m = p.scored.to(torch::kFloat);
  return (kl * m).sum() / m.sum().clamp_min(1);
}

std::vector<Decoded> SpeakerGenerate(Speaker& model, const std::vector<std::vector<float>>& img,
                                     const std::vector<std::vector<float>>& can, const std::vector<int64_t>& prefix,
                                     int n, double temperature, int max_words, torch::Generator* rng,
                                     bool first_greedy, bool per_row, SpeakerBatcher* batcher) {
  torch::NoGradGuard no_grad;
  if (prefix.empty()) throw std::invalid_argument("SpeakerGenerate: an empty prefix");
  per_row = per_row || model->is_training();
  if (model->is_training()) batcher = nullptr;  // its rows' dropout would depend on the batch
  if (batcher != nullptr && batcher->model().get() != model.get()) {
    throw std::invalid_argument("SpeakerGenerate: the batcher runs another speaker model");
  }
  SpeakerExample e{img, can, {}, 0, false};
  const std::vector<const SpeakerExample*> rows(per_row ? static_cast<size_t>(n) : 1, &e);
  SpeakerBatch p = Pack(rows, model->sizes.feature);
  auto [ctx, mask] = model->Encode(p.img, p.can, p.lengths);
  std::tuple<torch::Tensor, torch::Tensor> hc;
  torch::Tensor logits;
  if (per_row) {
    for (int64_t w : prefix) logits = model->DecodeStep(torch::full({n}, w, torch::kInt64), hc, ctx, mask);
  } else {
    // The prefix's LSTM in one pass; the last word's output attends, as DecodeStep's would.
    const torch::Tensor words = torch::tensor(prefix, torch::kInt64).unsqueeze(0);
    auto [out, state] = model->decoder->forward(model->embedding(words));  // h0 = c0 = 0, as DecodeStep's first
    auto [att, unused] = model->decoder_attention(out.select(1, out.size(1) - 1), ctx, mask);
    logits = model->projection(att).expand({n, -1}).contiguous();
    hc = {std::get<0>(state).expand({1, n, -1}).contiguous(), std::get<1>(state).expand({1, n, -1}).contiguous()};
    ctx = ctx.expand({n, -1, -1}).contiguous();
    mask = mask.expand({n, -1}).contiguous();
  }
  std::vector<Decoded> out(n);
  std::vector<bool> done(n, false);
  std::optional<SpeakerBatcher::Active> active;  // the batcher's worker waits for this call's steps
  if (batcher != nullptr) active.emplace(*batcher);
  for (int step = 0; step < max_words; ++step) {
    logits.index_put_({torch::indexing::Slice(), kPad}, -1e9f);
    logits.index_put_({torch::indexing::Slice(), kUnk}, -1e9f);
    const torch::Tensor log_p = torch::log_softmax(logits, 1).contiguous();
    torch::Tensor word;
    if (temperature <= 0) {
      word = logits.argmax(1);
    } else {
      const torch::Tensor probs = torch::softmax(logits / temperature, 1);
      word = rng != nullptr ? torch::multinomial(probs, 1, false, *rng).squeeze(1) : torch::multinomial(probs, 1).squeeze(1);
      if (first_greedy) word[0] = logits[0].argmax();
    }
    word = word.contiguous();
    const auto* w = word.data_ptr<int64_t>();
    const auto lp = log_p.accessor<float, 2>();
    bool all = true;
    for (int k = 0; k < n; ++k) {
      if (done[k]) continue;
      out[k].log_prob += lp[k][w[k]];
      if (w[k] == kEos) {
        done[k] = true;
      } else {
        out[k].words.push_back(w[k]);
        all = false;
      }
    }
    if (all) break;
    logits = batcher != nullptr ? batcher->DecodeStep(word, hc, ctx, mask) : model->DecodeStep(word, hc, ctx, mask);
  }
  return out;
}

SpeakerBleuResult SpeakerBleu(Speaker& model, const Vocab& vocab, const std::vector<SpeakerExample>& examples,
                              int max_words, const absl::flat_hash_set<std::string>& rooms) {
  model->eval();
  SpeakerBleuResult r;
  std::vector<std::vector<std::string>> hyp[2];
  std::vector<std::vector<std::vector<std::string>>> ref[2];
  for (const SpeakerExample& e : examples) {
    const std::vector<int64_t> prefix(e.words.begin(), e.words.begin() + e.scored_from);
    const std::vector<Decoded> d = SpeakerGenerate(model, e.img, e.can, prefix, 1, 0, max_words);
    const std::vector<int> ids(d[0].words.begin(), d[0].words.end());
    r.hypotheses.push_back(vocab.DecodeWords(ids));
    hyp[e.question].push_back(sim::SplitSentence(r.hypotheses.back()));
    ref[e.question].push_back({sim::SplitSentence(e.reference)});
  }
  r.question_count = static_cast<int>(hyp[1].size());
  r.answer_count = static_cast<int>(hyp[0].size());
  if (!hyp[1].empty()) r.questions = sim::CorpusBleu(hyp[1], ref[1]).bleu;
  if (!hyp[0].empty()) r.answers = sim::CorpusBleu(hyp[0], ref[0]).bleu;
  for (int q : {0, 1}) {
    std::vector<std::vector<std::string>> refs;
    for (const auto& rs : ref[q]) refs.push_back(rs[0]);
    (q ? r.question_scores : r.answer_scores) = sim::ScoreLanguage(hyp[q], refs, rooms);
  }
  return r;
}

absl::Status SaveCheckpoint(const std::string& dir, torch::nn::Module& model, torch::optim::Optimizer* optimizer,
                            const Vocab& vocab, const Manifest& m) {
  namespace fs = std::filesystem;
  const fs::path final_dir(dir);
  const fs::path tmp = final_dir.string() + absl::StrCat(".tmp-", ::getpid());
  std::error_code ec;
  fs::remove_all(tmp, ec);
  fs::create_directories(tmp, ec);
  if (ec) return absl::PermissionDeniedError(absl::StrCat(tmp.string(), ": ", ec.message()));
  try {
    torch::serialize::OutputArchive archive;
    model.save(archive);
    archive.save_to((tmp / "model.pt").string());
    if (optimizer != nullptr) torch::save(*optimizer, (tmp / "optimizer.pt").string());
  } catch (const std::exception& e) {
    return absl::InternalError(absl::StrCat(dir, ": cannot save weights: ", e.what()));
  }
  if (absl::Status st = vocab.Save((tmp / "vocab.txt").string()); !st.ok()) return st;
  const nlohmann::json j = {{"kind", m.kind},
                            {"sizes", {{"vocab", m.sizes.vocab}, {"feature", m.sizes.feature},
                                       {"word_embedding", m.sizes.word_embedding},
                                       {"action_embedding", m.sizes.action_embedding}, {"hidden", m.sizes.hidden},
                                       {"dropout", m.sizes.dropout}, {"feature_dropout", m.sizes.feature_dropout},
                                       {"target_cue", m.sizes.target_cue}}},
                            {"feature_kind", m.feature_kind},
                            {"history", m.history},
                            {"data", m.data},
                            {"seed", m.seed},
                            {"iterations", m.iterations},
                            {"commit", m.commit.empty() ? BuildCommit() : m.commit},
                            {"examples", m.examples},
                            {"init", m.init},
                            {"answer_views", m.answer_views}};
  if (absl::Status st = sim::WriteFileAtomically((tmp / "manifest.json").string(), j.dump(1)); !st.ok()) return st;
  const fs::path old = final_dir.string() + absl::StrCat(".old-", ::getpid());
  if (fs::exists(final_dir)) fs::rename(final_dir, old, ec);
  if (!ec) fs::rename(tmp, final_dir, ec);
  if (ec) return absl::PermissionDeniedError(absl::StrCat(dir, ": cannot move the checkpoint in place: ", ec.message()));
  fs::remove_all(old, ec);
  return absl::OkStatus();
}

absl::StatusOr<Manifest> ReadManifest(const std::string& dir) {
  const std::string path = dir + "/manifest.json";
  absl::StatusOr<std::string> text = sim::json::ReadFile(path);
  if (!text.ok()) return text.status();
  const nlohmann::json j = nlohmann::json::parse(*text, nullptr, false);
  if (j.is_discarded() || !j.is_object()) return absl::InvalidArgumentError(absl::StrCat(path, ": not a JSON object"));
  Manifest m;
  try {
    m.kind = j.at("kind").get<std::string>();
    const nlohmann::json& s = j.at("sizes");
    m.sizes.vocab = s.at("vocab").get<int64_t>();
    m.sizes.feature = s.at("feature").get<int64_t>();
    m.sizes.word_embedding = s.at("word_embedding").get<int64_t>();
    m.sizes.action_embedding = s.at("action_embedding").get<int64_t>();
    m.sizes.hidden = s.at("hidden").get<int64_t>();
    m.sizes.dropout = s.at("dropout").get<double>();
    m.sizes.feature_dropout = s.at("feature_dropout").get<double>();
    m.sizes.target_cue = s.value("target_cue", false);  // absent before the cue: off
    m.feature_kind = j.at("feature_kind").get<std::string>();
    m.history = j.value("history", "");
    m.data = j.value("data", "");
    m.seed = j.value("seed", uint64_t{0});
    m.iterations = j.value("iterations", 0);
    m.commit = j.value("commit", "");
    m.examples = j.value("examples", "");
    m.init = j.value("init", "");
    m.answer_views = j.value("answer_views", "");
  } catch (const std::exception& e) {
    return absl::InvalidArgumentError(absl::StrCat(path, ": ", e.what()));
  }
  return m;
}

absl::Status LoadWeights(const std::string& dir, torch::nn::Module& model, torch::optim::Optimizer* optimizer) {
  try {
    torch::serialize::InputArchive archive;
    archive.load_from(dir + "/model.pt");
    model.load(archive);
    if (optimizer != nullptr) torch::load(*optimizer, dir + "/optimizer.pt");
  } catch (const std::exception& e) {
    return absl::InvalidArgumentError(absl::StrCat(dir, ": cannot load weights: ", std::string(e.what()).substr(0, 300)));
  }
  return absl::OkStatus();
}

namespace {

// Shuffled order with wrap-around reshuffles, as the reference's minibatches.
class Batcher {
 public:
  Batcher(size_t n, uint64_t seed) : order_(n), rng_(seed) {
    std::iota(order_.begin(), order_.end(), 0);
    std::shuffle(order_.begin(), order_.end(), rng_);
  }
  std::vector<size_t> Next(size_t b) {
    std::vector<size_t> out;
    while (out.size() < b) {
      if (at_ == order_.size()) {
        std::shuffle(order_.begin(), order_.end(), rng_);
        at_ = 0;
      }
      out.push_back(order_[at_++]);
    }
    return out;
  }
  void Skip(size_t batches, size_t b) {
    for (size_t k = 0; k < batches; ++k) Next(b);
  }

 private:
  std::vector<size_t> order_;
  std::mt19937_64 rng_;
  size_t at_ = 0;
};

template <typename Example, typename Step>
absl::StatusOr<double> Loop(torch::nn::Module& model, torch::optim::Optimizer& optimizer, const Vocab& vocab,
                            const std::vector<Example>& examples, const TrainOptions& o, Manifest manifest,
                            const std::function<void(const TrainLog&)>& log, Step step,
                            const std::function<void()>& after_backward = nullptr,
                            const std::function<void(int)>& on_start = nullptr) {
  if (examples.empty()) return absl::InvalidArgumentError("training data: no examples");
  if (o.batch < 1 || o.iterations < 0 || o.log_every < 1) {
    return absl::InvalidArgumentError("batch and log_every must be >= 1, iterations >= 0");
  }
  int start = 0;
  if (o.resume && !o.out.empty() && std::filesystem::exists(o.out + "/manifest.json")) {
    absl::StatusOr<Manifest> old = ReadManifest(o.out);
    if (!old.ok()) return old.status();
    if (old->kind != manifest.kind) {
      return absl::FailedPreconditionError(absl::StrCat(o.out, ": a ", old->kind, " checkpoint, not a ", manifest.kind));
    }
    if (old->sizes.hidden != manifest.sizes.hidden) {
      return absl::FailedPreconditionError(absl::StrCat(o.out, ": trained with hidden size ", old->sizes.hidden,
                                                        ", not ", manifest.sizes.hidden, " (--hidden)"));
    }
    if (old->sizes.target_cue != manifest.sizes.target_cue) {
      return absl::FailedPreconditionError(absl::StrCat(o.out, ": trained ", old->sizes.target_cue ? "with" : "without",
                                                        " the target cue, this run ", manifest.sizes.target_cue ? "with" : "without",
                                                        " it (--target-cue)"));
    }
    if (absl::Status st = LoadWeights(o.out, model, &optimizer); !st.ok()) return st;
    start = old->iterations;
  }
  Batcher batcher(examples.size(), o.seed);
  batcher.Skip(static_cast<size_t>(start), static_cast<size_t>(o.batch));
  if (on_start) on_start(start);
  double window = 0, last = 0;
  int in_window = 0;
  auto t0 = std::chrono::steady_clock::now();
  for (int it = start + 1; it <= o.iterations; ++it) {
    model.train();
    std::vector<const Example*> batch;
    for (size_t k : batcher.Next(static_cast<size_t>(o.batch))) batch.push_back(&examples[k]);
    optimizer.zero_grad();
    torch::Tensor loss = step(batch);
    loss.backward();
    if (after_backward) after_backward();
    optimizer.step();
    window += loss.item<double>();
    ++in_window;
    if (it % o.log_every == 0 || it == o.iterations) {
      const double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
      last = window / in_window;
      log({it, last, in_window * o.batch / std::max(secs, 1e-9)});
      window = 0;
      in_window = 0;
      if (!o.out.empty()) {
        manifest.iterations = it;
        if (absl::Status st = SaveCheckpoint(o.out, model, &optimizer, vocab, manifest); !st.ok()) return st;
      }
      t0 = std::chrono::steady_clock::now();
    }
  }
  return last;
}

}  // namespace

absl::StatusOr<double> TrainNavigator(Navigator& model, const Vocab& vocab, const sim::FeatureStore& features,
                                      const std::vector<NavExample>& examples, const TrainOptions& o, History history,
                                      const std::function<void(const TrainLog&)>& log) {
  torch::manual_seed(o.seed);
  torch::Generator rng = at::detail::createCPUGenerator(o.seed);
  torch::optim::Adam optimizer(model->parameters(), torch::optim::AdamOptions(o.learning_rate).weight_decay(o.weight_decay));
  Manifest m{"navigator", model->sizes, features.kind(), std::string(HistoryName(history)), o.data_description, o.seed,
             0, "", o.examples, o.init};
  return Loop(*model, optimizer, vocab, examples, o, m, log, [&](const std::vector<const NavExample*>& batch) {
    return Rollout(model, features, batch, o.feedback, o.max_steps, /*with_loss=*/true, &rng).loss;
  });
}

absl::StatusOr<double> TrainNavigatorMixed(Navigator& model, const Vocab& vocab, const sim::FeatureStore& features,
                                           const std::vector<NavExample>& generated,
                                           const std::vector<NavExample>& original, double lambda,
                                           const TrainOptions& o, History history,
                                           const std::function<void(const TrainLog&)>& log) {
  if (lambda < 0 || lambda > 1) return absl::InvalidArgumentError(absl::StrCat("lambda ", lambda, ": expected 0..1"));
  if (original.empty()) return absl::InvalidArgumentError("original data: no examples");
  torch::manual_seed(o.seed);
  torch::Generator rng = at::detail::createCPUGenerator(o.seed);
  torch::optim::Adam optimizer(model->parameters(), torch::optim::AdamOptions(o.learning_rate).weight_decay(o.weight_decay));
  Manifest m{"navigator", model->sizes, features.kind(), std::string(HistoryName(history)), o.data_description, o.seed,
             0, "", o.examples, o.init};
  // The original batches follow their own shuffled order, from the same seed (so a resume finds them).
  Batcher originals(original.size(), o.seed + 1);
  return Loop(*model, optimizer, vocab, generated, o, m, log, [&](const std::vector<const NavExample*>& batch) {
    std::vector<const NavExample*> human;
    for (size_t k : originals.Next(batch.size())) human.push_back(&original[k]);
    const torch::Tensor gen = Rollout(model, features, batch, o.feedback, o.max_steps, /*with_loss=*/true, &rng).loss;
    const torch::Tensor orig = Rollout(model, features, human, o.feedback, o.max_steps, /*with_loss=*/true, &rng).loss;
    return lambda * gen + (1 - lambda) * orig;
  }, nullptr, [&](int start) { originals.Skip(static_cast<size_t>(start), static_cast<size_t>(o.batch)); });
}

absl::StatusOr<double> TrainSpeaker(Speaker& model, const Vocab& vocab, const std::vector<SpeakerExample>& examples,
                                    const TrainOptions& o, const std::string& feature_kind,
                                    const std::function<void(const TrainLog&)>& log) {
  torch::manual_seed(o.seed);
  torch::optim::RMSprop optimizer(model->parameters(), torch::optim::RMSpropOptions(o.learning_rate));
  Manifest m{"speaker", model->sizes, feature_kind, "", o.data_description, o.seed, 0, "", "", o.init, o.answer_views};
  return Loop(
      *model, optimizer, vocab, examples, o, m, log,
      [&](const std::vector<const SpeakerExample*>& batch) { return SpeakerLoss(model, batch); },
      [&] { torch::nn::utils::clip_grad_norm_(model->parameters(), 40.0); });
}

}  // namespace navchat::agents
