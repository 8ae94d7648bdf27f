#include "agents/step_batcher.h"

#include <stdexcept>
#include <string>
#include <vector>

namespace navchat::agents {

StepBatcher::StepBatcher(Navigator model, int max_batch, std::chrono::microseconds max_wait)
    : model_(std::move(model)), max_batch_(std::max(1, max_batch)), max_wait_(max_wait) {
  worker_ = std::thread([this] { Run(); });
}

StepBatcher::~StepBatcher() {
  {
    std::lock_guard<std::mutex> lock(mu_);
    stop_ = true;
  }
  arrived_.notify_all();
  worker_.join();
}

torch::Tensor StepBatcher::Step(NavigatorState& state, int64_t prev_action, const torch::Tensor& feature) {
  Row row{&state, prev_action, feature, {}};
  std::unique_lock<std::mutex> lock(mu_);
  queue_.push_back(&row);
  arrived_.notify_one();
  finished_.wait(lock, [&] { return row.done; });
  // LibTorch errors of the worker thread are the caller's (a throw there would end the process).
  if (!row.error.empty()) throw std::runtime_error("step batcher: " + row.error);
  return row.logits;
}

int64_t StepBatcher::batches() const {
  std::lock_guard<std::mutex> lock(mu_);
  return batches_;
}

int64_t StepBatcher::rows() const {
  std::lock_guard<std::mutex> lock(mu_);
  return rows_;
}

void StepBatcher::Run() {
  torch::NoGradGuard no_grad;
  std::unique_lock<std::mutex> lock(mu_);
  while (true) {
    arrived_.wait(lock, [&] { return stop_ || !queue_.empty(); });
    if (stop_ && queue_.empty()) return;
    // A little longer for the others of a burst (branches started together arrive within microseconds).
    arrived_.wait_for(lock, max_wait_, [&] { return stop_ || static_cast<int>(queue_.size()) >= max_batch_; });
    std::vector<Row*> batch;
    while (!queue_.empty() && static_cast<int>(batch.size()) < max_batch_) {
      batch.push_back(queue_.front());
      queue_.pop_front();
    }
    lock.unlock();
    std::vector<torch::Tensor> h, c, ctx, mask, feature;
    std::vector<int64_t> prev;
    for (Row* r : batch) {
      h.push_back(r->state->h);
      c.push_back(r->state->c);
      ctx.push_back(r->state->ctx);
      mask.push_back(r->state->mask);
      feature.push_back(r->feature);
      prev.push_back(r->prev);
    }
    // Everything LibTorch does for the batch is inside the try: a failure goes back to the batch's
    // callers (a throw in this thread would end the process).
    std::string error;
    std::vector<torch::Tensor> out_h(batch.size()), out_c(batch.size()), out_logits(batch.size());
    try {
      NavigatorState s{torch::cat(h), torch::cat(c), torch::cat(ctx), torch::cat(mask)};
      const torch::Tensor logits = model_->Step(s, torch::tensor(prev, torch::kInt64), torch::cat(feature));
      for (size_t i = 0; i < batch.size(); ++i) {
        const int64_t k = static_cast<int64_t>(i);
        out_h[i] = s.h.slice(0, k, k + 1).clone();
        out_c[i] = s.c.slice(0, k, k + 1).clone();
        out_logits[i] = logits.slice(0, k, k + 1).clone();
      }
    } catch (const std::exception& e) {
      error = e.what();
      if (error.empty()) error = "LibTorch error";
    }
    lock.lock();
    for (size_t i = 0; i < batch.size(); ++i) {
      if (error.empty()) {
        batch[i]->state->h = std::move(out_h[i]);
        batch[i]->state->c = std::move(out_c[i]);
        batch[i]->logits = std::move(out_logits[i]);
      } else {
        batch[i]->error = error;
      }
      batch[i]->done = true;
    }
    ++batches_;
    rows_ += static_cast<int64_t>(batch.size());
    finished_.notify_all();
  }
}

}  // namespace navchat::agents
