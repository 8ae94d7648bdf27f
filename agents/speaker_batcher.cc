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

torch::Tensor SpeakerBatcher::DecodeStep(const torch::Tensor& word, std::tuple<torch::Tensor, torch::Tensor>& hc,
                                         const torch::Tensor& ctx, const torch::Tensor& mask) {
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
    arrived_.wait_for(lock, max_wait_, [&] { return stop_ || queued_rows_ >= max_rows_; });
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
        torch::Tensor ctx = torch::zeros({k->ctx->size(0), T, k->ctx->size(2)});
        torch::Tensor mask = torch::ones({k->mask->size(0), T}, torch::kBool);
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
    // Each call's state its own copy (a view would keep the whole batch alive).
    logits = out.split_with_sizes(sizes, 0);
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
