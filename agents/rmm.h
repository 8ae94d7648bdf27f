// RMM training (paper §4, Table 2): self-play on training games with the navigator and speaker being
// trained, every game played by the one game engine (engine/game.h) over a simulator port — the
// in-process core by default, or a running navchat-sim — with branch rollouts chosen by the
// simulator's own goal progress. Then, on the followed trajectory, with gradients:
//   navigator: ce·J_CE + actor·(−Σ_t A_t log π(a_t)) + critic·½ Σ_t A_t², with the paper's k-step
//     advantage A_t = r_{t+1} + … + r_{t+k} + V(I_{t+k}) − V(I_t) (k = td_steps; k = 1 is
//     r_{t+1} + V(I_{t+1}) − V(I_t)), A a constant in the actor term and V(I_{t+k}) the target in the critic
//     term (the semi-gradient); the actor term starts after critic_warmup iterations; r_{t+1} the goal progress of
//     action t (the evaluator's per-point GP of the game's score), V the critic on the decoder state
//     (the critic trains its own head: the state is detached into it), V = 0 after a stop and the
//     critic's value of the state reached when the game ran out of actions; J_CE the cross-entropy
//     against the shortest-path teacher's action at every visited state;
//   speaker (questioner and guide are one model): its cross-entropy on training dialogues plus the
//     policy gradient −(v_chosen − mean_b v_b)·(log p(question) + log p(answer)) of the chosen branch's
//     question and answer at each branched question (log-probabilities a word, the mean over the game's
//     branched questions): the practical form of the paper's "composite navigator loss from the branch
//     with the max goal progress", as the words are discrete.
// Sums over a game's steps, means over the games. Every random choice (games, dropout masks, samples)
// is seeded from (seed, iteration, game), so a resumed run repeats an uninterrupted one and each game's
// gradient is the same whichever process computes it (data-parallel ranks split the games).
#ifndef NAVCHAT_AGENTS_RMM_H_
#define NAVCHAT_AGENTS_RMM_H_

#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "agents/models.h"
#include "agents/tokenizer.h"
#include "agents/training.h"
#include "engine/ports.h"
#include "navchat/v1/agents.pb.h"
#include "simulator/episode.h"
#include "simulator/features.h"
#include "simulator/world.h"

namespace navchat::agents {

struct RmmWeights {
  double ce = 1.0;          // J_CE
  double actor = 1.0;       // −Σ A log π
  double critic = 1.0;      // ½ Σ A²
  double speaker_ce = 1.0;  // the speaker's CE on training dialogues
  double speaker_pg = 0.1;  // the chosen branch's question and answer, by advantage
};

struct RmmOptions {
  int iterations = 300;
  int batch = 10;          // games an iteration (all ranks together)
  uint64_t seed = 1;
  History history = History::kAllQa;
  // The games: branches (N), rollouts, ask_every, max_actions, ... of the engine; rule is progress.
  v1::GameOptions game;
  RmmWeights weights;
  double navigator_lr = 1e-4, navigator_weight_decay = 5e-4;  // Adam, as pretraining
  double speaker_lr = 1e-4;                                   // RMSprop, clip 40, as pretraining
  bool train_speaker = true;
  int critic_warmup = 5;     // iterations that train the critic (and CE) before the actor term starts
  int td_steps = 20;         // k of the k-step advantage (1: one step; 0: to the game's end)
  int speaker_examples = 1;  // CE examples a game
  int checkpoint_every = 10;
  int val_every = 10;        // 0: never
  int val_games = 40;        // the first of the validation games (0: all)
  int max_batch = 256;       // decoder steps and encodings of concurrent rollouts batched (<= 1: none)
  int history_cache = 4096;
  // Threads of the navigator's batcher (its encodings and decoder steps); 0: one a core, at most 4 (2
  // against 1 on the 2-core machine: 28.3 s against 31.8 s an iteration, bench/rmm_iteration.sh).
  int batch_workers = 0;
  int speaker_max_batch = 256;  // rows of concurrent speaker calls' word steps batched (<= 1: none)
  std::string out;           // checkpoint folder (the navigator's; the speaker's in out/speaker)
  bool resume = false;
  std::string data_description;
};

// One iteration's figures (this process's games; the trainer's caller sums ranks if it must).
struct RmmLog {
  int iteration = 0;
  int games = 0;
  double loss = 0, ce = 0, actor = 0, critic = 0, speaker_ce = 0, speaker_pg = 0;  // means over games
  double reward = 0;       // mean goal progress of the games played (m)
  double advantage = 0;    // mean over branched questions of v_chosen − mean_b v_b (m)
  int steps = 0;           // actions learned from
  double play_seconds = 0, learn_seconds = 0, games_per_second = 0;
  double forward_seconds = 0, backward_seconds = 0;  // of learn_seconds: the losses, their gradients
  std::string play_usage;  // where the play's time went: port calls, the navigator's batcher
  std::optional<double> val_gp;  // every val_every iterations
  std::string Json() const;      // one line of progress.jsonl (without play_usage)
};

// Where the games are played: the ports of a simulator for navigators (sessions, forks), guides
// (planner views) and evaluators (scores). In-process: one admin port for all three.
struct RmmSimulator {
  engine::SimulatorPort* navigator = nullptr;
  engine::SimulatorPort* guide = nullptr;
  engine::SimulatorPort* evaluator = nullptr;
  std::string guide_name = "guide";  // the guide credential's name, which sessions name
};

// What a game taught: the losses of one played game, with gradients (the model's current mode).
struct GameLosses {
  torch::Tensor ce, actor, critic;     // navigator, summed over the game's steps
  torch::Tensor speaker_pg;            // summed over its branched questions (undefined: none)
  int steps = 0;
  double reward = 0;                   // the game's goal progress
  std::vector<double> advantages;      // per branched question
  std::vector<double> log_probs;       // log π(a_t) of each action as replayed (the policy as it played)
};

class DataParallel;

class RmmTrainer {
 public:
  // `train` are the training games (with goals; the trainer's teacher reads them), `val` those
  // validated on (may be empty); `speaker_examples` the speaker's CE data; `sim` plays them (null: an
  // in-process core over train and val). Checks the models against each other and the features.
  static absl::StatusOr<std::unique_ptr<RmmTrainer>> Create(
      std::shared_ptr<const sim::World> world, std::shared_ptr<const sim::FeatureStore> features,
      std::vector<sim::Episode> train, std::vector<sim::Episode> val, std::vector<SpeakerExample> speaker_examples,
      Navigator navigator, Manifest navigator_manifest, Speaker speaker, Manifest speaker_manifest, Vocab vocab,
      RmmOptions options, std::optional<RmmSimulator> sim = std::nullopt);
  ~RmmTrainer();

  // Runs to options.iterations from the start (or the checkpoint in options.out with resume),
  // checkpointing every checkpoint_every iterations and at the end; `log` after each iteration. With
  // `data_parallel`, this rank plays its share of each batch (game k on rank k mod world size), the
  // gradients are averaged over the ranks, and rank 0 alone validates, logs progress and checkpoints
  // (a resume reads --out on every rank: the ranks share it, and start from rank 0's weights).
  absl::Status Run(const std::function<void(const RmmLog&)>& log, DataParallel* data_parallel = nullptr);
  // One iteration: plays games [rank share of] the batch, learns, steps the optimizers. With
  // `reduce`, gradients go through it after backward (data-parallel: all-reduce and average).
  absl::StatusOr<RmmLog> Iterate(int iteration, int rank = 0, int world_size = 1,
                                 const std::function<absl::Status(std::vector<torch::Tensor>&)>& reduce = nullptr);
  // Mean goal progress of the validation games, greedy (N=1).
  absl::StatusOr<double> Validate();

  // The parts, for tests and benchmarks: games played at once with the current weights (no
  // gradients), game k with seeds[k], on the training or the validation simulator; and one training
  // game's losses from its record.
  absl::StatusOr<std::vector<v1::GameRecord>> Play(const std::vector<const sim::Episode*>& games,
                                                   const v1::GameOptions& options, const std::vector<uint64_t>& seeds,
                                                   bool validation);
  // `seed` draws the game's dropout masks (training mode).
  absl::StatusOr<GameLosses> Losses(const sim::Episode& episode, const v1::GameRecord& record, uint64_t seed = 0);
  // Several games' losses in one pass of the navigator (its histories encoded together, its decoder
  // steps batched), game k's dropout masks from seeds[k] alone: each game's losses and gradients are
  // those of Losses on it alone (to rounding), whatever the batch.
  absl::StatusOr<std::vector<GameLosses>> BatchLosses(const std::vector<const sim::Episode*>& episodes,
                                                      const std::vector<const v1::GameRecord*>& records,
                                                      const std::vector<uint64_t>& seeds);
  // A played training game as navigator examples (the data-augmentation baseline's): for each of its
  // exchanges, the history under the condition up to and including it, from where it was asked, the
  // teacher supervising to the goal — as NavigatorExamples(kExchange) makes them from a recorded game.
  absl::StatusOr<std::vector<NavExample>> Examples(const sim::Episode& episode, const v1::GameRecord& record) const;
  // The games of an iteration (all ranks), and the seed of game k of it.
  std::vector<const sim::Episode*> Games(int iteration) const;
  uint64_t GameSeed(int iteration, int k) const;

  absl::Status Save(int iteration);
  // The iteration of the checkpoint in options.out (0: none), its weights and optimizers loaded.
  absl::StatusOr<int> Restore();

  Navigator& navigator() { return navigator_; }
  Speaker& speaker() { return speaker_; }
  std::vector<torch::Tensor> Parameters();  // navigator's then speaker's (when trained)
  const RmmOptions& options() const { return o_; }

 private:
  struct Impl;
  RmmTrainer(std::unique_ptr<Impl> impl, Navigator navigator, Speaker speaker, RmmOptions options);
  // The speaker's policy-gradient term of a game (out.speaker_pg, out.advantages).
  absl::Status SpeakerPolicyLoss(const sim::Episode& episode, const v1::GameRecord& record, GameLosses& out);
  std::unique_ptr<Impl> impl_;
  Navigator navigator_;
  Speaker speaker_;
  RmmOptions o_;
  std::string last_usage_;
};

}  // namespace navchat::agents

#endif  // NAVCHAT_AGENTS_RMM_H_
