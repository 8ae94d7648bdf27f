#include "agents/registry.h"

#include <random>

#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "agents/models.h"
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
  void Reset(const EpisodeContext& c) override {
    goal_ = c.goal;
    scene_ = nullptr;
  }
  void Update(const EpisodeContext&) override {}
  sim::Action Act(const sim::NavState& s) override {
    if (goal_.empty()) return sim::Action::kStop;  // no oracle information: nothing to follow
    if (scene_ != &s.scene()) {
      scene_ = &s.scene();
      dist_ = sim::ForwardDistances(s.scene(), goal_);
    }
    return TeacherAction(s, goal_, dist_);
  }

 private:
  std::vector<int> goal_;
  const sim::Scene* scene_ = nullptr;
  std::vector<double> dist_;
};

// Uniform over the five moves, stopping with probability 1/20 a step.
class RandomNavigator final : public NavigatorAgent {
 public:
  explicit RandomNavigator(uint64_t seed) : seed_(seed), rng_(seed) {}
  std::string name() const override { return "random"; }
  void Reset(const EpisodeContext&) override { rng_.seed(seed_); }
  void Update(const EpisodeContext&) override {}
  sim::Action Act(const sim::NavState& s) override {
    if (rng_() % 20 == 0) return sim::Action::kStop;
    return NoBlindForward(s, static_cast<sim::Action>(rng_() % 5));
  }

 private:
  uint64_t seed_;
  std::mt19937_64 rng_;
};

// Forward whenever it can, else turn right; stops after 40 actions.
class ForwardNavigator final : public NavigatorAgent {
 public:
  std::string name() const override { return "forward"; }
  void Reset(const EpisodeContext&) override {}
  void Update(const EpisodeContext&) override {}
  sim::Action Act(const sim::NavState& s) override {
    if (s.steps() >= 40) return sim::Action::kStop;
    return s.Navigable().empty() ? sim::Action::kRight : sim::Action::kForward;
  }
};

class LearnedNavigator final : public NavigatorAgent {
 public:
  LearnedNavigator(Navigator model, Vocab vocab, History history, std::shared_ptr<const sim::FeatureStore> features)
      : model_(std::move(model)), vocab_(std::move(vocab)), history_(history), features_(std::move(features)) {
    model_->eval();
  }
  std::string name() const override { return "learned"; }
  void Reset(const EpisodeContext& c) override {
    Encode(c);
    prev_ = kStartAction;
  }
  void Update(const EpisodeContext& c) override {
    // New dialogue: the history is encoded again; the decoder's recurrent state carries on (the
    // released code re-initialised it here, losing the navigation memory: brief B7).
    torch::NoGradGuard no_grad;
    const torch::Tensor h = state_.h, c_state = state_.c;
    Encode(c);
    state_.h = h;
    state_.c = c_state;
  }
  sim::Action Act(const sim::NavState& s) override {
    torch::NoGradGuard no_grad;
    const int64_t D = features_->dim();
    torch::Tensor feature = torch::zeros({1, D});
    absl::StatusOr<std::span<const float>> row = features_->Get(s.scene().scan(), s.scene().viewpoint(s.viewpoint()).id);
    if (row.ok()) std::memcpy(feature.data_ptr<float>(), row->data() + static_cast<size_t>(s.view_index()) * D, D * sizeof(float));
    torch::Tensor logits = model_->Step(state_, torch::full({1}, prev_, torch::kInt64), feature);
    if (s.Navigable().empty()) logits[0][static_cast<int>(sim::Action::kForward)] = -1e9f;
    prev_ = logits.argmax(1).item<int64_t>();
    return static_cast<sim::Action>(prev_);
  }

 private:
  void Encode(const EpisodeContext& c) {
    torch::NoGradGuard no_grad;
    const std::vector<int> ids = vocab_.EncodeHistory(c.dialogue, c.target, history_);
    torch::Tensor history = torch::tensor(std::vector<int64_t>(ids.begin(), ids.end()), torch::kInt64).unsqueeze(0);
    state_ = model_->Encode(history);
  }
  Navigator model_;
  Vocab vocab_;
  History history_;
  std::shared_ptr<const sim::FeatureStore> features_;
  NavigatorState state_;
  int64_t prev_ = kStartAction;
};

class ScriptedSpeaker final : public SpeakerAgent {
 public:
  explicit ScriptedSpeaker(uint64_t seed) : guide_(seed), questioner_(seed) {}
  std::string name() const override { return "scripted"; }
  std::string Ask(const sim::Scene& scene, int viewpoint, int view, absl::string_view target, int turn) override {
    return questioner_.Ask(scene, viewpoint, view, target, turn);
  }
  std::string Answer(const sim::Scene& scene, int viewpoint, double heading, std::span<const int> path,
                     absl::string_view target, std::span<const int> ends, absl::string_view question) override {
    return guide_.Answer(scene, viewpoint, heading, path, target, ends, question);
  }

 private:
  sim::ScriptedGuide guide_;
  sim::ScriptedQuestioner questioner_;
};

class LearnedSpeaker final : public SpeakerAgent {
 public:
  LearnedSpeaker(Speaker model, Vocab vocab, std::shared_ptr<const sim::FeatureStore> features)
      : model_(std::move(model)), vocab_(std::move(vocab)), features_(std::move(features)) {
    model_->eval();
  }
  std::string name() const override { return "learned"; }
  std::string Ask(const sim::Scene& scene, int viewpoint, int view, absl::string_view target, int) override {
    std::vector<std::vector<float>> img, can;
    SpeakerViews(*features_, scene, std::vector<int>{viewpoint}, (view % sim::kHeadingSteps) * sim::kAngleStep, &img, &can);
    return Decode(img, can, SpeakerPrefix(vocab_, target, "", false));
  }
  std::string Answer(const sim::Scene& scene, int, double heading, std::span<const int> path, absl::string_view target,
                     std::span<const int>, absl::string_view question) override {
    std::vector<std::vector<float>> img, can;
    SpeakerViews(*features_, scene, path, heading, &img, &can);
    return Decode(img, can, SpeakerPrefix(vocab_, target, question, true));
  }

 private:
  std::string Decode(const std::vector<std::vector<float>>& img, const std::vector<std::vector<float>>& can,
                     const std::vector<int64_t>& prefix) {
    const std::vector<Decoded> out = SpeakerGenerate(model_, img, can, prefix, 1, 0.0, 40);
    return vocab_.DecodeWords(std::vector<int>(out[0].words.begin(), out[0].words.end()));
  }
  Speaker model_;
  Vocab vocab_;
  std::shared_ptr<const sim::FeatureStore> features_;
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
  absl::StatusOr<Vocab> vocab = Vocab::Load(dir + "/vocab.txt");
  if (!vocab.ok()) return vocab.status();
  Model model(m->sizes);
  if (absl::Status st = LoadWeights(dir, *model); !st.ok()) return st;
  return Learned<Model>{std::move(model), *std::move(vocab), *std::move(m)};
}

}  // namespace

absl::StatusOr<std::unique_ptr<NavigatorAgent>> MakeNavigator(const std::string& spec,
                                                              std::shared_ptr<const sim::FeatureStore> features,
                                                              uint64_t seed) {
  if (spec == "teacher") return std::make_unique<TeacherNavigator>();
  if (spec == "random") return std::make_unique<RandomNavigator>(seed);
  if (spec == "forward") return std::make_unique<ForwardNavigator>();
  if (absl::StartsWith(spec, "learned:")) {
    auto loaded = LoadLearned<Navigator>(spec.substr(8), "navigator", features.get());
    if (!loaded.ok()) return loaded.status();
    absl::StatusOr<History> history = ParseHistory(loaded->manifest.history);
    if (!history.ok()) return history.status();
    return std::make_unique<LearnedNavigator>(std::move(loaded->model), std::move(loaded->vocab), *history, features);
  }
  return absl::InvalidArgumentError(absl::StrCat("navigator '", spec, "': expected teacher, random, forward or learned:DIR"));
}

absl::StatusOr<std::unique_ptr<SpeakerAgent>> MakeSpeaker(const std::string& spec,
                                                          std::shared_ptr<const sim::FeatureStore> features,
                                                          uint64_t seed) {
  if (spec == "scripted") return std::make_unique<ScriptedSpeaker>(seed);
  if (absl::StartsWith(spec, "learned:")) {
    auto loaded = LoadLearned<Speaker>(spec.substr(8), "speaker", features.get());
    if (!loaded.ok()) return loaded.status();
    return std::make_unique<LearnedSpeaker>(std::move(loaded->model), std::move(loaded->vocab), features);
  }
  return absl::InvalidArgumentError(absl::StrCat("speaker '", spec, "': expected scripted or learned:DIR"));
}


}  // namespace navchat::agents
