#include "agents/speaker_batcher.h"

#include <algorithm>
#include <stdexcept>

namespace navchat::agents {

SpeakerBatcher::SpeakerBatcher(Speaker model, int max_rows, std::chrono::microseconds max_wait)
    : model_(std::move(model)), max_rows_(std::max(1, max_rows)), max_wait_(max_wait), worker_([this] { Run(); }) {}

SpeakerBatcher::~SpeakerBatcher() {
  {
    std::lock_guard<std::mutex> lock(mu_);
    stop_ = true;
  }
  arrived_.notify_all();
  worker_.join();
}

SpeakerBatcher::Active::Active(SpeakerBatcher& b) : b_(b) {
  std::lock_guard<std::mutex> lock(b_.mu_);
  ++b_.active_;
}

SpeakerBatcher::Active::~Active() {
  {
    std::lock_guard<std::mutex> lock(b_.mu_);
    --b_.active_;
  }
  b_.arrived_.notify_all();  // the worker may be waiting for this caller's next step
}

torch::Tensor SpeakerBatcher::DecodeStep(const torch::Tensor& word, std::tuple<torch::Tensor, torch::Tensor>& hc,
                                         const torch::Tensor& ctx, const torch::Tensor& mask) {
  // Checked here, so that a malformed call fails alone, not the batch it would join.
  const int64_t H = model_->sizes.hidden;
  auto bad = [](const std::string& what) { throw std::invalid_argument("speaker batcher: " + what); };
  if (!word.defined() || word.dim() != 1 || word.size(0) < 1) bad("word: expected [n], n >= 1");
  const int64_t n = word.size(0);
  for (const torch::Tensor* t : {&std::get<0>(hc), &std::get<1>(hc)}) {
    if (!t->defined() || t->dim() != 3 || t->size(0) != 1 || t->size(1) != n || t->size(2) != H) {
      bad("hc: expected two defined [1, n, hidden] states");
    }
  }
  if (!ctx.defined() || ctx.dim() != 3 || ctx.size(0) != n || ctx.size(1) < 1 || ctx.size(2) != H) {
    bad("ctx: expected [n, T, hidden]");
  }
  if (!mask.defined() || mask.dim() != 2 || mask.size(0) != n || mask.size(1) != ctx.size(1) ||
      mask.scalar_type() != torch::kBool) {
    bad("mask: expected bool [n, T]");
  }
  Call call{&word, &hc, &ctx, &mask};
  std::unique_lock<std::mutex> lock(mu_);
  queue_.push_back(&call);
  queued_rows_ += word.size(0);
  arrived_.notify_one();
  finished_.wait(lock, [&] { return call.done; });
  // LibTorch errors of the worker thread are the caller's (a throw there would end the process).
  if (!call.error.empty()) throw std::runtime_error("speaker batcher: " + call.error);
  return std::move(call.logits);
}

SpeakerBatcher::Usage SpeakerBatcher::usage() const {
  std::lock_guard<std::mutex> lock(mu_);
  return usage_;
}

void SpeakerBatcher::Run() {
  torch::NoGradGuard no_grad;
  std::unique_lock<std::mutex> lock(mu_);
  while (true) {
    arrived_.wait(lock, [&] { return stop_ || !queue_.empty(); });
    if (stop_ && queue_.empty()) return;
    arrived_.wait_for(lock, max_wait_, [&] {
      return stop_ || queued_rows_ >= max_rows_ || static_cast<int64_t>(queue_.size()) >= active_;
    });
    std::vector<Call*> batch;
    int64_t rows = 0;
    // At least one call; more while they fit.
    while (!queue_.empty() && (batch.empty() || rows + queue_.front()->word->size(0) <= max_rows_)) {
      rows += queue_.front()->word->size(0);
      batch.push_back(queue_.front());
      queue_.pop_front();
    }
    queued_rows_ -= rows;
    lock.unlock();
    RunBatch(batch);
    lock.lock();
    finished_.notify_all();
  }
}

// Everything LibTorch does is inside the try: a failure goes back to the batch's callers.
void SpeakerBatcher::RunBatch(const std::vector<Call*>& batch) {
  std::string error;
  std::vector<torch::Tensor> logits, h, c;
  const auto start = std::chrono::steady_clock::now();
  int64_t rows = 0;
  try {
    int64_t T = 1;
    for (const Call* k : batch) T = std::max(T, k->ctx->size(1));
    std::vector<torch::Tensor> words, hs, cs, ctxs, masks;
    for (const Call* k : batch) {
      words.push_back(*k->word);
      hs.push_back(std::get<0>(*k->hc));
      cs.push_back(std::get<1>(*k->hc));
      const int64_t n = k->ctx->size(1);
      if (n == T) {
        ctxs.push_back(*k->ctx);
        masks.push_back(*k->mask);
      } else {  // padded to T: the padding is masked, its attention weight zero
        torch::Tensor ctx = k->ctx->new_zeros({k->ctx->size(0), T, k->ctx->size(2)});
        torch::Tensor mask = k->mask->new_ones({k->mask->size(0), T});
        ctx.slice(1, 0, n).copy_(*k->ctx);
        mask.slice(1, 0, n).copy_(*k->mask);
        ctxs.push_back(std::move(ctx));
        masks.push_back(std::move(mask));
      }
      rows += k->word->size(0);
    }
    std::tuple<torch::Tensor, torch::Tensor> state{torch::cat(hs, 1), torch::cat(cs, 1)};
    const torch::Tensor out = model_->DecodeStep(torch::cat(words), state, torch::cat(ctxs), torch::cat(masks));
    std::vector<int64_t> sizes;
    for (const Call* k : batch) sizes.push_back(k->word->size(0));
    // Each call's logits and state its own copies (a view would keep the whole batch alive).
    for (const torch::Tensor& t : out.split_with_sizes(sizes, 0)) logits.push_back(t.clone());
    for (const torch::Tensor& t : std::get<0>(state).split_with_sizes(sizes, 1)) h.push_back(t.clone());
    for (const torch::Tensor& t : std::get<1>(state).split_with_sizes(sizes, 1)) c.push_back(t.clone());
  } catch (const std::exception& e) {
    error = e.what();
    if (error.empty()) error = "LibTorch error";
  }
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  std::lock_guard<std::mutex> lock(mu_);
  usage_.batches += 1;
  usage_.calls += static_cast<int64_t>(batch.size());
  usage_.rows += rows;
  usage_.seconds += seconds;
  for (size_t i = 0; i < batch.size(); ++i) {
    if (error.empty()) {
      batch[i]->logits = std::move(logits[i]);
      *batch[i]->hc = {std::move(h[i]), std::move(c[i])};
    } else {
      batch[i]->error = error;
    }
    batch[i]->done = true;
  }
}

}  // namespace navchat::agents
