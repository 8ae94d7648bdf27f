// Encoded dialogue histories of a learned navigator, shared by the navigator and its clones: the
// branches of an RMM step and the rollouts of one exchange hand the navigator the same dialogue, and
// encoding it is most of a Rollout's time. Keyed by the history's token ids (the model is fixed, so
// equal ids give an equal encoding); at most `capacity` entries, the least recently used dropped.
// Concurrent callers of one key encode it once: the branches of an RMM step start together, and the
// first encodes while the others wait for it. The cached tensors are never written (a navigator's
// Step assigns new h and c). Thread-safe.
#ifndef NAVCHAT_AGENTS_HISTORY_CACHE_H_
#define NAVCHAT_AGENTS_HISTORY_CACHE_H_

#include <cstdint>
#include <functional>
#include <future>
#include <list>
#include <map>
#include <mutex>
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
    order_.emplace_front(ids, promise.get_future().share());
    index_.emplace(ids, order_.begin());
    while (static_cast<int>(order_.size()) > capacity_) {
      index_.erase(order_.back().first);
      order_.pop_back();
    }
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
  const int capacity_;
  mutable std::mutex mu_;
  std::list<Entry> order_;  // most recently used first
  std::map<std::vector<int64_t>, std::list<Entry>::iterator> index_;
  int64_t hits_ = 0, misses_ = 0;
};

}  // namespace navchat::agents

#endif  // NAVCHAT_AGENTS_HISTORY_CACHE_H_
