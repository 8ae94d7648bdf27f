// Pretraining data, rollouts and training loops for the navigator and the speaker; checkpoints with a
// manifest. Seeded: the same data, options and seed give the same weights.
#ifndef NAVCHAT_AGENTS_TRAINING_H_
#define NAVCHAT_AGENTS_TRAINING_H_

#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "agents/models.h"
#include "agents/tokenizer.h"
#include "simulator/episode.h"
#include "simulator/features.h"
#include "simulator/language.h"
#include "simulator/metrics.h"
#include "simulator/nav_state.h"

namespace navchat::agents {

class SpeakerBatcher;

// One navigation example: a start, the goal room, and the navigator's encoded history.
struct NavExample {
  std::string id;
  const sim::Scene* scene = nullptr;
  int start = -1;
  double heading = 0;
  std::vector<int> goal;
  std::vector<int64_t> history;  // kHistoryLength ids
  int target_object = -1;        // TargetObject(the episode's target): what the target cue reads
};

// The target's object category (sim::ObjectIndex), what the navigator's target cue reads; -1 when the
// catalogue lacks it (its cue is then zeros).
int TargetObject(absl::string_view target);
// A navigator of `sizes` with the target cue reads the semantic features' object fields: an error naming
// the features otherwise (OK without the cue).
absl::Status CheckTargetCue(const ModelSizes& sizes, const sim::FeatureStore& features);
// What a navigator of `sizes` reads at `s`, NavigatorInputWidth(sizes) floats into `out`: the features of
// the view s faces (zeros when the store lacks the viewpoint); then, with sizes.target_cue, the target
// object's field (sim::Semantic().objects + target_object) of the viewpoint's features, over its 12 level
// views: the least (0.5 or more only when the target is in the room s stands in), the view s faces, the
// most (how near the nearest of its rooms in sight is). The navigator could read all of it by turning.
void NavigatorInput(const ModelSizes& sizes, const sim::FeatureStore& features, const sim::NavState& s,
                    int target_object, float* out);

// The dialogue an episode carries: NDH's history before the start, a CVDN game's whole dialogue.
std::vector<Turn> EpisodeDialogue(const sim::Episode& episode);

// A vocabulary from the episodes' dialogues and target names.
Vocab BuildVocab(const std::vector<sim::Episode>& episodes, int min_count);

// Where a navigator's examples start. kExchange, what a game shows: for every exchange of a game, the
// history under the condition up to and including that exchange, from where its question was asked (an
// NDH instance is one exchange: its history, from its start). kGame, the reference's pretraining: each
// episode from its start with its whole dialogue. Either way the teacher supervises to the goal room.
enum class ExampleStarts { kExchange, kGame };
absl::StatusOr<ExampleStarts> ParseExampleStarts(absl::string_view name);  // "exchange", "game"
absl::string_view ExampleStartsName(ExampleStarts starts);

// `ndh_goal`: what an NDH instance's teacher walks to (NDH's supervision, tasks/NDH/env.py's path_type):
// the goal room (kEndViewpoints), or the last viewpoint of its planner_path, player_path or trusted_path
// (the player's when it passes planner_path[-1], else the planner's: the CVDN paper's mixed target).
std::vector<NavExample> NavigatorExamples(const std::vector<sim::Episode>& episodes, const sim::World& world,
                                          const Vocab& vocab, History history,
                                          ExampleStarts starts = ExampleStarts::kExchange,
                                          sim::GoalKind ndh_goal = sim::GoalKind::kEndViewpoints);

enum class Feedback { kTeacher, kSample, kArgmax };  // teacher forcing, student forcing, greedy
absl::StatusOr<Feedback> ParseFeedback(absl::string_view name);

struct RolloutResult {
  std::vector<std::vector<int>> trajectories;  // viewpoints, the start first, one per action
  std::vector<std::vector<sim::Action>> actions;
  torch::Tensor loss;                          // sum over steps of CE against the teacher, mean over the batch
  int steps = 0;                               // decoder steps taken (the longest episode)
};

// Runs a batch of episodes to stop or `max_steps` actions. `rng` drives sampling.
RolloutResult Rollout(Navigator& model, const sim::FeatureStore& features, const std::vector<const NavExample*>& batch,
                      Feedback feedback, int max_steps, bool with_loss, torch::Generator* rng = nullptr);

// One speaker example: visual context and the words, with a prefix that is not scored.
struct SpeakerExample {
  std::vector<std::vector<float>> img, can;  // T x feature
  std::vector<int64_t> words;                // <BOS> <TAR> target [<NAV> question] <ROLE> words... <EOS>
  int scored_from = 0;                       // index of the first word the loss counts (after <ROLE>)
  bool question = false;                     // navigator's question or guide's answer
  std::string reference;                     // the words as said (for BLEU)
};

// What the guide's answer is conditioned on (the manifest's `answer_views`): the views along its planner
// path only ("path", checkpoints before it was recorded); or first the navigator's own view — where it
// faces, paired with the view toward the path's next node — then the path ("navigator+path"); or that,
// with every view's heading (the semantic features' angle fields) turned relative to where the navigator
// faces ("relative", as the R2R features give headings), so that which way to turn is in the input.
enum class AnswerViews { kPath, kNavigatorThenPath, kRelative };
// "relative" needs the semantic features' layout.
absl::Status CheckAnswerViews(AnswerViews views, const sim::FeatureStore& features);
absl::StatusOr<AnswerViews> ParseAnswerViews(absl::string_view name);  // "" reads as "path"
std::string AnswerViewsName(AnswerViews views);

// Questions (the view at the asking point) and answers (AnswerViews, from the place and heading it
// was asked at) of the episodes' dialogues, positions from the dialogue's nav_idx along the recorded path.
absl::StatusOr<std::vector<SpeakerExample>> SpeakerExamples(const std::vector<sim::Episode>& episodes,
                                                            const sim::World& world, const sim::FeatureStore& features,
                                                            const Vocab& vocab, AnswerViews answer_views);
// Prefix ids for a call: questioner (`question` empty) or guide.
std::vector<int64_t> SpeakerPrefix(const Vocab& vocab, absl::string_view target, absl::string_view question, bool guide);
// The speaker's visual context at a place: one view (questioner) or the planner path's views (guide).
void SpeakerViews(const sim::FeatureStore& features, const sim::Scene& scene, std::span<const int> path,
                  double heading, std::vector<std::vector<float>>* img, std::vector<std::vector<float>>* can);
// The guide's context for an answer: `path` starts where the navigator stands, facing `heading`.
void GuideViews(const sim::FeatureStore& features, const sim::Scene& scene, std::span<const int> path, double heading,
                AnswerViews views, std::vector<std::vector<float>>* img, std::vector<std::vector<float>>* can);

// Mean over the batch of the CE of the scored words; `batch` indexes into `examples`.
torch::Tensor SpeakerLoss(Speaker& model, const std::vector<const SpeakerExample*>& batch);
// Each example's summed log-probability of its scored words, [B] (the RMM speaker's policy gradient).
torch::Tensor SpeakerLogProbs(Speaker& model, const std::vector<const SpeakerExample*>& batch);
// The mean over the batch's scored words of KL(model ‖ reference) between the two speakers' next-word
// distributions, each word predicted from the example's own words before it (the RMM speaker's anchor to
// its pretrained self); both in eval mode (as the speaker speaks: no dropout), gradients to `model` only.
torch::Tensor SpeakerKl(Speaker& model, Speaker& reference, const std::vector<const SpeakerExample*>& batch);

struct Decoded {
  std::vector<int64_t> words;  // without the prefix, up to and without <EOS>
  double log_prob = 0;
};
// n decodes of one context, as one batch: greedy when temperature <= 0, else sampled at that
// temperature — all of them, or with `first_greedy` all but the first, which is the greedy decode.
// The n rows share their views and prefix (non-empty): in eval mode (no dropout) both are encoded
// once, the prefix in one pass of the decoder's LSTM (its words' attention and vocabulary projection are
// not needed: only the last one's are read), then the rows go on from there; `per_row` runs every row
// through the encoder and the prefix word by word instead (training mode always does, each row's
// dropout its own): the same decodes (ModelsTest.SpeakerRowsShareTheirEncodingAndPrefix). With a
// `batcher` (of this model, else std::invalid_argument; used in eval mode only), the words' steps run
// batched with concurrent calls' (equal to float rounding: SpeakerBatcher).
std::vector<Decoded> SpeakerGenerate(Speaker& model, const std::vector<std::vector<float>>& img,
                                     const std::vector<std::vector<float>>& can, const std::vector<int64_t>& prefix,
                                     int n, double temperature, int max_words, torch::Generator* rng = nullptr,
                                     bool first_greedy = false, bool per_row = false, SpeakerBatcher* batcher = nullptr);

// Corpus BLEU-4 (as `navchat bleu`) of the speaker's greedy questions and answers against the
// examples' own (each from its context: the questioner's view; the guide's path and the question said).
// Beside BLEU, what the utterances say against their references (sim::ScoreLanguage: exact matches, the
// first direction and room named, variety), the rooms being the words in `rooms`.
struct SpeakerBleuResult {
  double questions = 0, answers = 0;
  int question_count = 0, answer_count = 0;
  sim::LanguageScores question_scores, answer_scores;
  std::vector<std::string> hypotheses;  // in the examples' order
};
SpeakerBleuResult SpeakerBleu(Speaker& model, const Vocab& vocab, const std::vector<SpeakerExample>& examples,
                              int max_words = 40, const absl::flat_hash_set<std::string>& rooms = {});

struct TrainOptions {
  int iterations = 2000;
  int batch = 10;
  double learning_rate = 1e-4;
  double weight_decay = 5e-4;  // navigator (Adam); the speaker uses RMSprop without decay, clip 40
  uint64_t seed = 1;
  Feedback feedback = Feedback::kSample;
  int max_steps = 80;
  int log_every = 100;
  std::string out;              // checkpoint folder
  bool resume = false;
  std::string data_description;  // written to the manifest
  std::string examples;          // navigator: ExampleStartsName; written to the manifest
  std::string init;              // a checkpoint the weights started from (fine-tuning); written to the manifest
  std::string answer_views;      // speaker: AnswerViewsName; written to the manifest
};

struct TrainLog {
  int iteration;
  double loss;
  double examples_per_second;
};

// Trains, logging every log_every iterations, checkpointing to options.out at each log and at the end
// (model, optimizer, vocabulary, manifest; through a temporary folder and a rename).
absl::StatusOr<double> TrainNavigator(Navigator& model, const Vocab& vocab, const sim::FeatureStore& features,
                                      const std::vector<NavExample>& examples, const TrainOptions& options,
                                      History history, const std::function<void(const TrainLog&)>& log);
// The data-augmentation baseline's training (paper §4): one pass over `generated` in batches, each
// batch's loss lambda·CE(generated batch) + (1 − lambda)·CE(a batch of `original`), as TrainNavigator
// otherwise (iterations: options.iterations; checkpoints, resume and logs alike).
absl::StatusOr<double> TrainNavigatorMixed(Navigator& model, const Vocab& vocab, const sim::FeatureStore& features,
                                           const std::vector<NavExample>& generated,
                                           const std::vector<NavExample>& original, double lambda,
                                           const TrainOptions& options, History history,
                                           const std::function<void(const TrainLog&)>& log);
absl::StatusOr<double> TrainSpeaker(Speaker& model, const Vocab& vocab, const std::vector<SpeakerExample>& examples,
                                    const TrainOptions& options, const std::string& feature_kind,
                                    const std::function<void(const TrainLog&)>& log);

struct Manifest {
  std::string kind;  // "navigator" or "speaker"
  ModelSizes sizes;
  std::string feature_kind;
  std::string history;
  std::string data;
  uint64_t seed = 0;
  int iterations = 0;
  std::string commit;
  std::string examples;  // navigator: "exchange" or "game"
  std::string init;      // the checkpoint fine-tuned from, if any
  std::string answer_views;  // speaker: AnswerViewsName ("" in older checkpoints: "path")
};
absl::Status SaveCheckpoint(const std::string& dir, torch::nn::Module& model, torch::optim::Optimizer* optimizer,
                            const Vocab& vocab, const Manifest& manifest);
absl::StatusOr<Manifest> ReadManifest(const std::string& dir);
// A speaker checkpoint's answer views (its manifest `m`, read from `dir`), checked against `features`
// when given; errors name the manifest.
absl::StatusOr<AnswerViews> CheckpointAnswerViews(const std::string& dir, const Manifest& m,
                                                  const sim::FeatureStore* features);
// Loads weights into `model` (built from the manifest's sizes), and the optimizer when given.
absl::Status LoadWeights(const std::string& dir, torch::nn::Module& model, torch::optim::Optimizer* optimizer = nullptr);

}  // namespace navchat::agents

#endif  // NAVCHAT_AGENTS_TRAINING_H_
