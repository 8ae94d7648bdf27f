// Batches the free-running decoder steps of concurrent speaker calls (the questions and answers of
// every branch and game in flight): each caller submits its rows' step and waits; a worker runs the
// steps that arrived together as one Speaker::DecodeStep. A word's step reads all the decoder's weights
// (about 10 MB) for a handful of rows, so steps of many calls cost about as much as one. Each call
// keeps its own context; contexts of different lengths are padded and masked, so results equal
// unbatched calls' to float rounding (the products' last bits depend on the rows beside them; a
// near-tie can then pick another word: RMM play repeats bit for bit with --speaker-max-batch 0)
// (ModelsTest.BatchedSpeakerCallsDecodeAsEachAlone).
#ifndef NAVCHAT_AGENTS_SPEAKER_BATCHER_H_
#define NAVCHAT_AGENTS_SPEAKER_BATCHER_H_

#include <chrono>
#include <condition_variable>
#include <deque>
#include <mutex>
#include <string>
#include <thread>
#include <tuple>
#include <vector>

#include "agents/models.h"

namespace navchat::agents {

class SpeakerBatcher {
 public:
  // Batches of at most max_rows rows (a call of more runs alone); after a step arrives the worker waits
  // up to max_wait for the other active callers' (Active), which come back together, within
  // microseconds, with their next words — not at all when every active caller's step is there.
  explicit SpeakerBatcher(Speaker model, int max_rows = 256,
                          std::chrono::microseconds max_wait = std::chrono::microseconds(200));
  ~SpeakerBatcher();
  SpeakerBatcher(const SpeakerBatcher&) = delete;
  SpeakerBatcher& operator=(const SpeakerBatcher&) = delete;

  // A caller between its first and last DecodeStep (SpeakerGenerate's decoding loop), counted while
  // it lives so that the worker knows whom to wait for.
  class Active {
   public:
    explicit Active(SpeakerBatcher& b);
    ~Active();
    Active(const Active&) = delete;
    Active& operator=(const Active&) = delete;

   private:
    SpeakerBatcher& b_;
  };

  // Speaker::DecodeStep of one call's n rows: word [n]; hc ([1, n, hidden] each, defined) advances;
  // ctx [n, T, hidden] and mask [n, T] (true = padding). Returns logits [n, vocab]. Throws
  // std::invalid_argument naming the tensor when the shapes are not these (before it joins a batch),
  // std::runtime_error with LibTorch's message when its batch fails.
  torch::Tensor DecodeStep(const torch::Tensor& word, std::tuple<torch::Tensor, torch::Tensor>& hc,
                           const torch::Tensor& ctx, const torch::Tensor& mask);
  const Speaker& model() const { return model_; }

  struct Usage {
    int64_t batches = 0, calls = 0, rows = 0;
    double seconds = 0;  // inside LibTorch
  };
  Usage usage() const;

 private:
  struct Call {
    const torch::Tensor* word;
    std::tuple<torch::Tensor, torch::Tensor>* hc;
    const torch::Tensor *ctx, *mask;
    torch::Tensor logits;
    std::string error;
    bool done = false;
  };
  void Run();
  void RunBatch(const std::vector<Call*>& batch);

  Speaker model_;
  const int max_rows_;
  const std::chrono::microseconds max_wait_;
  mutable std::mutex mu_;
  std::condition_variable arrived_, finished_;
  std::deque<Call*> queue_;
  int64_t queued_rows_ = 0;
  int64_t active_ = 0;  // callers inside an Active
  bool stop_ = false;
  Usage usage_;
  std::thread worker_;
};

}  // namespace navchat::agents

#endif  // NAVCHAT_AGENTS_SPEAKER_BATCHER_H_
