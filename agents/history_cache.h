// Encoded dialogue histories of a learned navigator, shared by the navigator and its clones: the
// branches of an RMM step and the rollouts of one exchange hand the navigator the same dialogue, and
// encoding it is most of a Rollout's time. Keyed by the history's token ids (the model is fixed, so
// equal ids give an equal encoding); at most `capacity` entries, the least recently used dropped (and
// as many dialogue prefixes, below).
// Concurrent callers of one key encode it once: the branches of an RMM step start together, and the
// first encodes while the others wait for it. The cached tensors are never written (a navigator's
// Step assigns new h and c).
// Beside them, the encoder's states after dialogues (a history's part before its target): the next
// exchange's history, and the nine of an RMM step, start with the dialogue encoded before, and the
// LSTM reads left to right, so only the new turns and the target need encoding (LearnedNavigator).
// Thread-safe.
#ifndef NAVCHAT_AGENTS_HISTORY_CACHE_H_
#define NAVCHAT_AGENTS_HISTORY_CACHE_H_

#include <cstdint>
#include <functional>
#include <future>
#include <list>
#include <map>
#include <mutex>
#include <optional>
#include <span>
#include <utility>
#include <vector>

#include "agents/models.h"

namespace navchat::agents {

class HistoryCache {
 public:
  explicit HistoryCache(int capacity) : capacity_(capacity < 1 ? 1 : capacity) {}

  // The encoding of `ids`: cached, being encoded by another caller (waited for), or `encode()`d here.
  // An exception of `encode` reaches every caller waiting on it, and nothing is cached.
  NavigatorState Get(const std::vector<int64_t>& ids, const std::function<NavigatorState()>& encode) {
    std::unique_lock<std::mutex> lock(mu_);
    auto it = index_.find(ids);
    if (it != index_.end()) {
      ++hits_;
      order_.splice(order_.begin(), order_, it->second);
      std::shared_future<NavigatorState> ready = it->second->second;
      lock.unlock();
      return ready.get();
    }
    ++misses_;
    std::promise<NavigatorState> promise;
    Emplace(ids, promise.get_future().share());
    lock.unlock();
    try {
      NavigatorState state = encode();
      promise.set_value(state);
      return state;
    } catch (...) {
      promise.set_exception(std::current_exception());
      lock.lock();
      auto failed = index_.find(ids);
      if (failed != index_.end()) {
        order_.erase(failed->second);
        index_.erase(failed);
      }
      throw;
    }
  }

  // For callers that encode several histories as one batch (LearnedNavigator::ResetAll): the encoding
  // of `ids` when it is cached or being encoded by another caller (waited for; a hit), else nullopt
  // (nothing counted: the caller encodes it and Inserts it, a miss).
  std::optional<NavigatorState> Find(const std::vector<int64_t>& ids) {
    std::unique_lock<std::mutex> lock(mu_);
    auto it = index_.find(ids);
    if (it == index_.end()) return std::nullopt;
    ++hits_;
    order_.splice(order_.begin(), order_, it->second);
    std::shared_future<NavigatorState> ready = it->second->second;
    lock.unlock();
    try {
      return ready.get();
    } catch (...) {
      return std::nullopt;  // the other caller's encoding failed: encode it here
    }
  }
  void Insert(const std::vector<int64_t>& ids, const NavigatorState& state) {
    std::lock_guard<std::mutex> lock(mu_);
    ++misses_;
    if (index_.count(ids) > 0) return;
    std::promise<NavigatorState> promise;
    promise.set_value(state);
    Emplace(ids, promise.get_future().share());
  }

  // The encoder LSTM's outputs over a dialogue's ids [1, n, hidden] and its state after them [1, hidden].
  struct Prefix {
    torch::Tensor out, h, c;
  };
  // The longest stored prefix ids[0, e) among the ends `ends`; its length is out.size(1).
  std::optional<Prefix> Longest(const std::vector<int64_t>& ids, std::span<const size_t> ends) {
    std::lock_guard<std::mutex> lock(mu_);
    for (auto e = ends.rbegin(); e != ends.rend(); ++e) {
      if (*e == 0 || *e > ids.size()) continue;
      auto it = prefix_index_.find(std::vector<int64_t>(ids.begin(), ids.begin() + static_cast<std::ptrdiff_t>(*e)));
      if (it == prefix_index_.end()) continue;
      ++prefix_hits_;
      prefix_order_.splice(prefix_order_.begin(), prefix_order_, it->second);
      return it->second->second;
    }
    ++prefix_misses_;
    return std::nullopt;
  }
  void Put(std::vector<int64_t> ids, Prefix prefix) {
    std::lock_guard<std::mutex> lock(mu_);
    if (prefix_index_.count(ids) > 0) return;
    prefix_order_.emplace_front(ids, std::move(prefix));
    prefix_index_.emplace(std::move(ids), prefix_order_.begin());
    while (static_cast<int>(prefix_order_.size()) > capacity_) {
      prefix_index_.erase(prefix_order_.back().first);
      prefix_order_.pop_back();
    }
  }
  int64_t prefix_hits() const {
    std::lock_guard<std::mutex> lock(mu_);
    return prefix_hits_;
  }
  int64_t prefix_misses() const {
    std::lock_guard<std::mutex> lock(mu_);
    return prefix_misses_;
  }

  int64_t hits() const {
    std::lock_guard<std::mutex> lock(mu_);
    return hits_;
  }
  int64_t misses() const {
    std::lock_guard<std::mutex> lock(mu_);
    return misses_;
  }
  int size() const {
    std::lock_guard<std::mutex> lock(mu_);
    return static_cast<int>(order_.size());
  }

 private:
  using Entry = std::pair<std::vector<int64_t>, std::shared_future<NavigatorState>>;
  // A new entry, most recently used, the least recently used dropped past capacity (mu_ held).
  void Emplace(const std::vector<int64_t>& ids, std::shared_future<NavigatorState> state) {
    order_.emplace_front(ids, std::move(state));
    index_.emplace(ids, order_.begin());
    while (static_cast<int>(order_.size()) > capacity_) {
      index_.erase(order_.back().first);
      order_.pop_back();
    }
  }
  const int capacity_;
  mutable std::mutex mu_;
  std::list<Entry> order_;  // most recently used first
  std::map<std::vector<int64_t>, std::list<Entry>::iterator> index_;
  int64_t hits_ = 0, misses_ = 0;
  using PrefixEntry = std::pair<std::vector<int64_t>, Prefix>;
  std::list<PrefixEntry> prefix_order_;  // most recently used first
  std::map<std::vector<int64_t>, std::list<PrefixEntry>::iterator> prefix_index_;
  int64_t prefix_hits_ = 0, prefix_misses_ = 0;
};

}  // namespace navchat::agents

#endif  // NAVCHAT_AGENTS_HISTORY_CACHE_H_
