#include "agents/step_batcher.h"

#include <algorithm>
#include <stdexcept>
#include <string>
#include <unordered_map>
#include <vector>

namespace navchat::agents {
namespace {

std::string ErrorText(const std::exception& e) {
  const std::string what = e.what();
  return what.empty() ? "LibTorch error" : what;
}

}  // namespace

template <typename T>
std::vector<T*> StepBatcher::Take(std::deque<T*>& queue) {
  std::vector<T*> batch;
  while (!queue.empty() && static_cast<int>(batch.size()) < max_batch_) {
    batch.push_back(queue.front());
    if (queue.front()->many) --many_queued_;
    queue.pop_front();
  }
  return batch;
}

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

NavigatorImpl::EncoderRun StepBatcher::RunEncoder(const torch::Tensor& ids, const torch::Tensor& h0,
                                                  const torch::Tensor& c0) {
  EncodeRow row{ids, h0, c0};
  std::unique_lock<std::mutex> lock(mu_);
  encodes_.push_back(&row);
  arrived_.notify_one();
  finished_.wait(lock, [&] { return row.done; });
  if (!row.error.empty()) throw std::runtime_error("step batcher: " + row.error);
  return std::move(row.result);
}

template <typename R>
void StepBatcher::RunTogether(std::deque<R*>& queue, std::vector<R>& rows) {
  std::unique_lock<std::mutex> lock(mu_);
  for (R& r : rows) {
    r.many = true;
    queue.push_back(&r);
  }
  many_queued_ += static_cast<int>(rows.size());
  arrived_.notify_all();
  finished_.wait(lock, [&] { return std::all_of(rows.begin(), rows.end(), [](const R& r) { return r.done; }); });
  for (const R& r : rows) {
    if (!r.error.empty()) throw std::runtime_error("step batcher: " + r.error);
  }
}

std::vector<torch::Tensor> StepBatcher::StepMany(std::span<NavigatorState* const> states,
                                                  std::span<const int64_t> prev_actions,
                                                  std::span<const torch::Tensor> features) {
  std::vector<Row> rows(states.size());
  for (size_t i = 0; i < rows.size(); ++i) rows[i] = {states[i], prev_actions[i], features[i], {}};
  RunTogether(queue_, rows);
  std::vector<torch::Tensor> out;
  for (Row& r : rows) out.push_back(std::move(r.logits));
  return out;
}

std::vector<NavigatorImpl::EncoderRun> StepBatcher::RunEncoderMany(std::span<const EncodeInput> inputs) {
  std::vector<EncodeRow> rows(inputs.size());
  for (size_t i = 0; i < rows.size(); ++i) rows[i] = {inputs[i].ids, inputs[i].h0, inputs[i].c0};
  RunTogether(encodes_, rows);
  std::vector<NavigatorImpl::EncoderRun> out;
  for (EncodeRow& r : rows) out.push_back(std::move(r.result));
  return out;
}

NavigatorState StepBatcher::Encode(const torch::Tensor& history) {
  const int64_t real = std::max<int64_t>(1, history.ne(0).sum().item<int64_t>());
  NavigatorImpl::EncoderRun run = RunEncoder(history.slice(1, 0, real), {}, {});
  torch::NoGradGuard no_grad;
  return model_->StartDecoder(run.out, history.eq(0), run.h, run.c);
}

int64_t StepBatcher::batches() const {
  std::lock_guard<std::mutex> lock(mu_);
  return batches_;
}

int64_t StepBatcher::rows() const {
  std::lock_guard<std::mutex> lock(mu_);
  return rows_;
}

StepBatcher::Usage StepBatcher::usage() const {
  std::lock_guard<std::mutex> lock(mu_);
  return usage_;
}

void StepBatcher::Run() {
  torch::NoGradGuard no_grad;
  std::unique_lock<std::mutex> lock(mu_);
  auto waiting = [&] { return static_cast<int>(queue_.size() + encodes_.size()); };
  while (true) {
    arrived_.wait(lock, [&] { return stop_ || waiting() > 0; });
    if (stop_ && waiting() == 0) return;
    // A little longer for the others of a burst (branches started together arrive within microseconds).
    arrived_.wait_for(lock, max_wait_, [&] { return stop_ || waiting() >= max_batch_ || many_queued_ > 0; });
    // Encodings wait on while more keep coming, each within max_wait of the one before, for about 16
    // max_waits at most (decoder steps queued meanwhile wait with them): the branches of an RMM step
    // reach the batcher spread out (each first observes its simulator session), and an encoding costs
    // little more for nine histories than for one.
    const auto deadline = std::chrono::steady_clock::now() + 16 * max_wait_;
    for (size_t seen = encodes_.size(); !stop_ && seen > 0 && static_cast<int>(seen) < max_batch_ && many_queued_ == 0;
         seen = encodes_.size()) {
      const bool more = arrived_.wait_for(lock, max_wait_, [&] { return stop_ || encodes_.size() > seen; });
      if (!more || std::chrono::steady_clock::now() >= deadline) break;
    }
    if (waiting() == 0) continue;  // another worker took them
    if (!encodes_.empty()) {  // encodings first: their callers' steps come after them
      std::vector<EncodeRow*> batch = Take(encodes_);
      lock.unlock();
      RunEncodes(std::move(batch));
    } else {
      std::vector<Row*> batch = Take(queue_);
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
  std::vector<NavigatorImpl::EncoderRun> out(batch.size());
  const auto start = std::chrono::steady_clock::now();
  const int64_t B = static_cast<int64_t>(batch.size()), H = model_->sizes.hidden;
  Usage add{.encode_batches = 1, .encode_rows = B};
  try {
    int64_t L = 1;
    for (const EncodeRow* r : batch) L = std::max(L, r->ids.size(1));
    torch::Tensor ids = torch::zeros({B, L}, torch::kInt64), lengths = torch::empty({B}, torch::kInt64);
    torch::Tensor h0 = torch::zeros({B, H}), c0 = torch::zeros({B, H});
    for (int64_t k = 0; k < B; ++k) {
      const EncodeRow& r = *batch[k];
      ids[k].slice(0, 0, r.ids.size(1)).copy_(r.ids[0]);
      lengths[k] = r.ids.size(1);
      add.encode_tokens += r.ids.size(1);
      if (r.h0.defined()) {
        h0[k].copy_(r.h0[0]);
        c0[k].copy_(r.c0[0]);
      }
    }
    add.encode_time_steps = L;
    const NavigatorImpl::EncoderRun run = model_->RunEncoder(ids, lengths, h0, c0);
    for (int64_t k = 0; k < B; ++k) {
      const int64_t own = batch[k]->ids.size(1);
      out[k] = {run.out.slice(0, k, k + 1).slice(1, 0, own).clone(), run.h.slice(0, k, k + 1).clone(),
                run.c.slice(0, k, k + 1).clone()};
    }
  } catch (const std::exception& e) {
    error = ErrorText(e);
  }
  add.encode_seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  Finish(batch, error, [&](EncodeRow* r, size_t i) { r->result = std::move(out[i]); }, add);
}

void StepBatcher::RunSteps(std::vector<Row*> batch) {
  // Rows sharing a dialogue context (the branches of one history, forks of one rollout) attend over it
  // once: StepShared, with no [rows, L, hidden] copy of the contexts.
  std::vector<torch::Tensor> h, c, feature;
  std::vector<int64_t> prev, context_of;
  std::vector<NavigatorState> contexts;
  std::unordered_map<const void*, int64_t> context_index;
  for (Row* r : batch) {
    h.push_back(r->state->h);
    c.push_back(r->state->c);
    feature.push_back(r->feature);
    prev.push_back(r->prev);
    const auto [at, added] = context_index.try_emplace(r->state->ctx.data_ptr(), static_cast<int64_t>(contexts.size()));
    if (added) contexts.push_back({{}, {}, r->state->ctx, r->state->mask});
    context_of.push_back(at->second);
  }
  std::string error;
  std::vector<torch::Tensor> out_h, out_c, out_logits;
  const auto start = std::chrono::steady_clock::now();
  Usage add{.step_batches = 1, .step_rows = static_cast<int64_t>(batch.size()), .step_contexts = static_cast<int64_t>(contexts.size())};
  try {
    torch::Tensor hs = torch::cat(h), cs = torch::cat(c);
    const torch::Tensor logits =
        model_->StepShared(hs, cs, torch::tensor(prev, torch::kInt64), torch::cat(feature), contexts, context_of);
    // Each row's state its own copy (a state outlives the batch: a view would keep all its rows alive);
    // the logits are read once, a view will do.
    for (const torch::Tensor& row : hs.split(1)) out_h.push_back(row.clone());
    for (const torch::Tensor& row : cs.split(1)) out_c.push_back(row.clone());
    out_logits = logits.split(1);
  } catch (const std::exception& e) {
    error = ErrorText(e);
  }
  add.step_seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  Finish(
      batch, error,
      [&](Row* r, size_t i) {
        r->state->h = std::move(out_h[i]);
        r->state->c = std::move(out_c[i]);
        r->logits = std::move(out_logits[i]);
      },
      add);
}

}  // namespace navchat::agents
