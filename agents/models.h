// The learned agents in LibTorch (paper §4.1, reference brief §4): the navigator (history encoder,
// attention decoder over actions, critic) and the speaker shared by questioner and guide. Sizes are
// the reference's; the feature size comes from the feature store. Only agents/ includes torch.
#ifndef NAVCHAT_AGENTS_MODELS_H_
#define NAVCHAT_AGENTS_MODELS_H_

#include <torch/torch.h>

#include <tuple>
#include <vector>

namespace navchat::agents {

struct ModelSizes {
  int64_t vocab = 1127;
  int64_t feature = 2048;  // per view
  int64_t word_embedding = 256;
  int64_t action_embedding = 32;
  int64_t hidden = 512;
  double dropout = 0.5;
  double feature_dropout = 0.3;  // speaker
  // Navigator: beside each step's view features, kTargetCue numbers on the target object that its own
  // viewpoint's semantic features give (NavigatorInput in agents/training.h). Off in the reference.
  bool target_cue = false;
};

inline constexpr int64_t kNavActions = 6;    // left right up down forward stop
inline constexpr int64_t kStartAction = 6;   // the previous action before the first step
inline constexpr int64_t kTargetCue = 3;     // ModelSizes::target_cue's numbers a step

// What the navigator's decoder reads a step beside the previous action: sizes.feature, and the target cue.
inline int64_t NavigatorInputWidth(const ModelSizes& s) { return s.feature + (s.target_cue ? kTargetCue : 0); }

// SoftDotAttention(dim, ctx_dim): q = W_in h; a = softmax(ctx q) (masked); h~ = tanh(W_out [c; h]).
struct SoftDotAttentionImpl : torch::nn::Module {
  SoftDotAttentionImpl(int64_t dim, int64_t ctx_dim);
  // h [B, dim], ctx [B, L, ctx_dim], mask [B, L] true where padded (may be undefined).
  std::tuple<torch::Tensor, torch::Tensor> forward(const torch::Tensor& h, const torch::Tensor& ctx,
                                                   const torch::Tensor& mask = {});
  // J queries a row at once: h [B, J, dim] against ctx [B, L, ctx_dim] with mask [B, L] (true where
  // padded): h~ [B, J, dim], one batched product (not B·J matrix-vector products, nor a copy of the
  // context a query).
  torch::Tensor Steps(const torch::Tensor& h, const torch::Tensor& ctx, const torch::Tensor& mask);
  torch::nn::Linear linear_in{nullptr}, linear_out{nullptr};
};
TORCH_MODULE(SoftDotAttention);

struct NavigatorState {
  torch::Tensor h, c;           // [B, hidden]
  torch::Tensor ctx, mask;      // [B, L, hidden], [B, L] (true = padding)
};

struct NavigatorImpl : torch::nn::Module {
  explicit NavigatorImpl(const ModelSizes& sizes);
  // history [B, 160] int64 (right-padded with 0). Each row needs at least one non-pad id.
  NavigatorState Encode(const torch::Tensor& history);
  // Encode for learning, of histories that share prefixes (a game's dialogues: each the one before
  // and an exchange more): the LSTM runs once over each distinct prefix of a group's rows (a token trie
  // a group), not once a row. ids[b]: row b's real ids (>= 1); group[b]: its group (rows of different
  // groups share nothing); L >= every row's length, the context's. Dropout (training): each trie node's
  // embedding from its group's seed and its place in the group's trie, the context by row_seeds (see
  // SetRowSeeds). Without dropout, Encode's states on each row padded to L.
  NavigatorState EncodeShared(const std::vector<std::vector<int64_t>>& ids, const std::vector<int64_t>& group,
                              int64_t L, const std::vector<uint64_t>& group_seeds, const std::vector<uint64_t>& row_seeds);
  // Inference, for encoding a history in pieces (a dialogue's shared prefix once): the encoder LSTM
  // over each row's first lengths[b] ids of `tokens` [B, L] (each >= 1), from the states h0, c0 [B,
  // hidden], both defined (zeros: a history's start). Returns the outputs [B, L, hidden], zero past each row's
  // length, and the LSTM states after each row's ids. Pieces run one after the other give the
  // outputs and states of the whole.
  struct EncoderRun {
    torch::Tensor out, h, c;
  };
  EncoderRun RunEncoder(const torch::Tensor& tokens, const torch::Tensor& lengths, const torch::Tensor& h0,
                        const torch::Tensor& c0);
  // Encode's decoder state from the encoder's outputs over a whole history's tokens (ctx [B, n,
  // hidden], zero-padded here to the mask's length L >= n), its padding mask [B, L] and the LSTM's
  // state after its last id.
  NavigatorState StartDecoder(const torch::Tensor& ctx, const torch::Tensor& mask, const torch::Tensor& h,
                              const torch::Tensor& c);
  // One decoder step: previous action [B] int64 (kStartAction first), current view feature [B,
  // NavigatorInputWidth(sizes)].
  // Returns logits [B, 6]; `state.h`/`state.c` advance.
  torch::Tensor Step(NavigatorState& state, const torch::Tensor& prev_action, const torch::Tensor& feature);
  // Step for rows that share dialogue contexts (inference: the step batcher's rollouts, whose branches
  // share a history each): h, c [B, hidden] advance; row b attends over contexts[context_of[b]] ([1, L,
  // hidden] with its mask [1, L], right-padded), each context once and only to its last real id, instead
  // of a [B, L, hidden] copy of every row's. Equals Step on the rows' own states.
  torch::Tensor StepShared(torch::Tensor& h, torch::Tensor& c, const torch::Tensor& prev_action,
                           const torch::Tensor& feature, const std::vector<NavigatorState>& contexts,
                           const std::vector<int64_t>& context_of);
  torch::Tensor Critic(const torch::Tensor& h);  // [B]
  // Step in two halves, for learning from a replayed trajectory, whose actions are known: the decoder's
  // recurrence alone (h, c advance; no attention: the recurrence does not read it), then the attention
  // and output of many steps at once — queries [S, J, hidden] (the decoder's h of J steps in each of S
  // rows), each row over its own context ctx [S, L, hidden] with mask [S, L] — logits [S, J, 6]: one
  // batched product where a step at a time would be S matrix-vector products (and their slow backward).
  void Recur(torch::Tensor& h, torch::Tensor& c, const torch::Tensor& prev_action, const torch::Tensor& feature);
  torch::Tensor Attend(const torch::Tensor& queries, const torch::Tensor& ctx, const torch::Tensor& mask);

  // Dropout (training) with masks drawn row by row from `seeds` — row r of every tensor dropped until
  // the next call from seeds[r] (a tensor of fewer rows: the first seeds) — so that a row's masks
  // depend on its seed and the order of the calls only,
  // not on the rows batched beside it: RMM learns a batch of games in one pass and each game's gradient
  // is the same in any batch, on any rank. Empty: the dropout module's masks.
  void SetRowSeeds(std::vector<uint64_t> seeds) {
    row_seeds_ = std::move(seeds);
    drop_calls_ = 0;
  }
  torch::Tensor Drop(const torch::Tensor& x);

  ModelSizes sizes;
  // encoder
  torch::nn::Embedding embedding{nullptr};
  torch::nn::LSTM encoder{nullptr};
  torch::nn::Linear encoder_to_decoder{nullptr};
  // decoder
  torch::nn::Embedding action_embedding{nullptr};
  torch::nn::LSTMCell decoder{nullptr};
  SoftDotAttention attention{nullptr};
  torch::nn::Linear decoder_out{nullptr};
  // critic
  torch::nn::Sequential critic{nullptr};
  torch::nn::Dropout dropout{nullptr};

 private:
  std::vector<uint64_t> row_seeds_;
  uint64_t drop_calls_ = 0;
};
TORCH_MODULE(Navigator);

// Speaker: a bi-LSTM over a sequence of (current view, next view) feature pairs — the questioner's
// current views, the guide's views along the planner path — and an attention LSTM decoder over words.
// Text it is conditioned on (target, the question) is fed as a decoder prefix that is not scored.
struct SpeakerImpl : torch::nn::Module {
  explicit SpeakerImpl(const ModelSizes& sizes);
  // img, can: [B, T, feature]; lengths: [B] int64 (>= 1). Returns ctx [B, T, hidden] and its mask.
  std::tuple<torch::Tensor, torch::Tensor> Encode(const torch::Tensor& img, const torch::Tensor& can,
                                                  const torch::Tensor& lengths);
  // Teacher-forced: words [B, W] int64; logits [B, W, vocab] for the next word at every position.
  torch::Tensor Decode(const torch::Tensor& words, const torch::Tensor& ctx, const torch::Tensor& mask);
  // One free-running step: word [B]; hidden state (h, c) [1, B, hidden] each (undefined: zeros).
  torch::Tensor DecodeStep(const torch::Tensor& word, std::tuple<torch::Tensor, torch::Tensor>& hc,
                           const torch::Tensor& ctx, const torch::Tensor& mask);

  ModelSizes sizes;
  // encoder
  torch::nn::LSTM lstm{nullptr};
  SoftDotAttention attention_layer{nullptr};
  torch::nn::LSTM post_lstm{nullptr};
  // decoder
  torch::nn::Embedding embedding{nullptr};
  torch::nn::LSTM decoder{nullptr};
  SoftDotAttention decoder_attention{nullptr};
  torch::nn::Linear projection{nullptr};
  torch::nn::Dropout dropout{nullptr}, feature_dropout{nullptr};
};
TORCH_MODULE(Speaker);

int64_t ParameterCount(const torch::nn::Module& module);

}  // namespace navchat::agents

#endif  // NAVCHAT_AGENTS_MODELS_H_
