// Batches the navigator's work of concurrent callers — decoder steps, and history encodings (or pieces
// of them) — : each caller submits one row and waits; a worker runs the rows that arrived together (up
// to max_batch, waiting at most max_wait for more; encodings while more keep coming, each within
// max_wait of the one before, for about 16 max_waits) through the Navigator as one batch. Rows are
// independent, so results equal unbatched calls. An encoding costs about as much for nine histories as
// for one (the LSTM's weights are read once a time step), so the branches of an RMM step, and games
// played at once, share them.
#ifndef NAVCHAT_AGENTS_STEP_BATCHER_H_
#define NAVCHAT_AGENTS_STEP_BATCHER_H_

#include <chrono>
#include <condition_variable>
#include <deque>
#include <mutex>
#include <span>
#include <string>
#include <thread>
#include <vector>

#include "agents/models.h"

namespace navchat::agents {

class StepBatcher {
 public:
  // `workers` threads take batches from the queue, each a LibTorch thread of its own (0: one a core, at
  // most 4), so that one can encode while another steps. On the 2-core machine a second worker changed
  // nothing measurable (bench/navigator_ab.sh ... --batch-workers 2), so one is the default.
  StepBatcher(Navigator model, int max_batch, std::chrono::microseconds max_wait = std::chrono::microseconds(300),
              int workers = 1);
  ~StepBatcher();
  StepBatcher(const StepBatcher&) = delete;
  StepBatcher& operator=(const StepBatcher&) = delete;

  // One row: `state` holds [1, ...] tensors and advances; feature [1, D]. Returns logits [1, 6].
  // Throws std::runtime_error with LibTorch's message when the batch fails (callers catch it at the
  // agent boundary); the worker goes on with the next batch.
  torch::Tensor Step(NavigatorState& state, int64_t prev_action, const torch::Tensor& feature);
  // One history [1, L] of ids, right-padded with <PAD>: its state, as Navigator::Encode gives it.
  // Throws as Step does.
  NavigatorState Encode(const torch::Tensor& history);
  // One piece of a history, ids [1, n] (n >= 1, no padding), from the encoder states h0, c0 [1, hidden]
  // (undefined: a history's start): Navigator::RunEncoder of that row. Throws as Step does.
  NavigatorImpl::EncoderRun RunEncoder(const torch::Tensor& ids, const torch::Tensor& h0, const torch::Tensor& c0);
  // Several rows at once, as one caller (an RMM step's rollouts, RunRolloutBatch): they are queued
  // together and the worker runs them at once, without waiting for more (others' rows already queued
  // join them, up to max_batch). Results in order; throws as Step does.
  std::vector<torch::Tensor> StepMany(std::span<NavigatorState* const> states, std::span<const int64_t> prev_actions,
                                      std::span<const torch::Tensor> features);
  struct EncodeInput {
    torch::Tensor ids, h0, c0;  // as RunEncoder's
  };
  std::vector<NavigatorImpl::EncoderRun> RunEncoderMany(std::span<const EncodeInput> inputs);
  // Batches run so far and rows in them (for tests and benchmarks).
  int64_t batches() const;
  int64_t rows() const;
  // What the worker did, by kind: batches, rows, seconds inside LibTorch; for encodings also the LSTM's
  // time steps (each batch runs as many as its longest history has tokens).
  struct Usage {
    int64_t encode_batches = 0, encode_rows = 0, encode_time_steps = 0, step_batches = 0, step_rows = 0;
    int64_t step_contexts = 0;  // distinct dialogue contexts in the step batches (summed)
    int64_t encode_tokens = 0;  // the rows' real ids (the LSTM's row-steps; its time steps are a batch's longest)
    double encode_seconds = 0, step_seconds = 0;
    Usage& operator+=(const Usage& o) {
      encode_batches += o.encode_batches;
      encode_rows += o.encode_rows;
      encode_time_steps += o.encode_time_steps;
      step_batches += o.step_batches;
      step_rows += o.step_rows;
      step_contexts += o.step_contexts;
      encode_tokens += o.encode_tokens;
      encode_seconds += o.encode_seconds;
      step_seconds += o.step_seconds;
      return *this;
    }
  };
  Usage usage() const;

 private:
  struct Row {
    NavigatorState* state;
    int64_t prev;
    torch::Tensor feature, logits;
    std::string error;  // the batch's LibTorch error, if it failed
    bool done = false;
    bool many = false;  // queued by StepMany: the worker does not wait for more
  };
  struct EncodeRow {
    torch::Tensor ids, h0, c0;
    NavigatorImpl::EncoderRun result;
    std::string error;
    bool done = false;
    bool many = false;
  };
  // Takes up to max_batch rows from the front of `queue` (the caller holds the lock).
  template <typename T>
  std::vector<T*> Take(std::deque<T*>& queue);
  // Queues `rows` together (marked `many`) and waits for all; throws the first one's error.
  template <typename R>
  void RunTogether(std::deque<R*>& queue, std::vector<R>& rows);
  void Run();
  void RunSteps(std::vector<Row*> batch);
  void RunEncodes(std::vector<EncodeRow*> batch);
  // Under the lock: each row gets its result (`set`) or the batch's error, and is done.
  template <typename R, typename Set>
  void Finish(const std::vector<R*>& batch, const std::string& error, Set set, Usage add) {
    std::lock_guard<std::mutex> lock(mu_);
    usage_ += add;
    for (size_t i = 0; i < batch.size(); ++i) {
      if (error.empty()) {
        set(batch[i], i);
      } else {
        batch[i]->error = error;
      }
      batch[i]->done = true;
    }
    ++batches_;
    rows_ += static_cast<int64_t>(batch.size());
  }

  Navigator model_;
  const int max_batch_;
  const std::chrono::microseconds max_wait_;
  mutable std::mutex mu_;
  std::condition_variable arrived_, finished_;
  std::deque<Row*> queue_;
  std::deque<EncodeRow*> encodes_;
  int many_queued_ = 0;  // rows of StepMany / RunEncoderMany in the queues
  bool stop_ = false;
  int64_t batches_ = 0, rows_ = 0;
  Usage usage_;
  std::vector<std::thread> workers_;
};

}  // namespace navchat::agents

#endif  // NAVCHAT_AGENTS_STEP_BATCHER_H_
