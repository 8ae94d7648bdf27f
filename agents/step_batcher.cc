#include "agents/step_batcher.h"

#include <algorithm>
#include <stdexcept>
#include <string>
#include <vector>

namespace navchat::agents {
namespace {

// Up to `n` rows from the front of `queue` (the caller holds the lock).
template <typename T>
std::vector<T*> Take(std::deque<T*>& queue, int n) {
  std::vector<T*> batch;
  while (!queue.empty() && static_cast<int>(batch.size()) < n) {
    batch.push_back(queue.front());
    queue.pop_front();
  }
  return batch;
}

std::string ErrorText(const std::exception& e) {
  const std::string what = e.what();
  return what.empty() ? "LibTorch error" : what;
}

}  // namespace

StepBatcher::StepBatcher(Navigator model, int max_batch, std::chrono::microseconds max_wait, int workers)
    : model_(std::move(model)), max_batch_(std::max(1, max_batch)), max_wait_(max_wait) {
  if (workers <= 0) workers = static_cast<int>(std::clamp(std::thread::hardware_concurrency(), 1u, 4u));
  for (int k = 0; k < workers; ++k) workers_.emplace_back([this] { Run(); });
}

StepBatcher::~StepBatcher() {
  {
    std::lock_guard<std::mutex> lock(mu_);
    stop_ = true;
  }
  arrived_.notify_all();
  for (std::thread& t : workers_) t.join();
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

NavigatorState StepBatcher::Encode(const torch::Tensor& history) {
  EncodeRow row{history};
  std::unique_lock<std::mutex> lock(mu_);
  encodes_.push_back(&row);
  arrived_.notify_one();
  finished_.wait(lock, [&] { return row.done; });
  if (!row.error.empty()) throw std::runtime_error("step batcher: " + row.error);
  return std::move(row.state);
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
  auto waiting = [&] { return static_cast<int>(queue_.size() + encodes_.size()); };
  while (true) {
    arrived_.wait(lock, [&] { return stop_ || waiting() > 0; });
    if (stop_ && waiting() == 0) return;
    // A little longer for the others of a burst (branches started together arrive within microseconds).
    arrived_.wait_for(lock, max_wait_, [&] { return stop_ || waiting() >= max_batch_; });
    if (!encodes_.empty()) {  // encodings first: their callers' steps come after them
      std::vector<EncodeRow*> batch = Take(encodes_, max_batch_);
      lock.unlock();
      RunEncodes(std::move(batch));
    } else {
      std::vector<Row*> batch = Take(queue_, max_batch_);
      lock.unlock();
      RunSteps(std::move(batch));
    }
    lock.lock();
    finished_.notify_all();
  }
}

// Everything LibTorch does for a batch is inside a try: a failure goes back to the batch's callers (a
// throw in this thread would end the process). Both run without the lock and mark their rows under it.
void StepBatcher::RunEncodes(std::vector<EncodeRow*> batch) {
  std::string error;
  std::vector<NavigatorState> out(batch.size());
  try {
    int64_t L = 0;
    for (const EncodeRow* r : batch) L = std::max(L, r->history.size(1));
    std::vector<torch::Tensor> rows;
    for (const EncodeRow* r : batch) {
      rows.push_back(r->history.size(1) == L ? r->history
                                              : torch::cat({r->history, torch::zeros({1, L - r->history.size(1)}, torch::kInt64)}, 1));
    }
    const NavigatorState s = model_->Encode(torch::cat(rows));
    for (size_t i = 0; i < batch.size(); ++i) {
      const int64_t k = static_cast<int64_t>(i), own = batch[i]->history.size(1);
      out[i] = {s.h.slice(0, k, k + 1).clone(), s.c.slice(0, k, k + 1).clone(),
                s.ctx.slice(0, k, k + 1).slice(1, 0, own).clone(), s.mask.slice(0, k, k + 1).slice(1, 0, own).clone()};
    }
  } catch (const std::exception& e) {
    error = ErrorText(e);
  }
  Finish(batch, error, [&](EncodeRow* r, size_t i) { r->state = std::move(out[i]); });
}

void StepBatcher::RunSteps(std::vector<Row*> batch) {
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
    error = ErrorText(e);
  }
  Finish(batch, error, [&](Row* r, size_t i) {
    r->state->h = std::move(out_h[i]);
    r->state->c = std::move(out_c[i]);
    r->logits = std::move(out_logits[i]);
  });
}

}  // namespace navchat::agents
