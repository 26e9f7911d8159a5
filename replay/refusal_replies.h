// Which of a peer's refusals the shard explains. Every reply costs a wake-up of the shard's
// I/O thread and of the peer's: a participant that keeps sending requests the shard refuses
// for good (a buggy script holding the run secret, at 2000 a second in the hostile soak)
// would otherwise make the shard spend as much on explaining as on serving. Polyak's own
// clients stop at the first such refusal (writer.cpp, sampler.cpp), so they always get it.
//
// Each peer (ROUTER routing id) has a bucket of `burst` replies that refills at `per_s`; a
// refusal beyond it is counted but not answered. Retryable refusals (a busy shard, a sample
// request that waited too long) are not asked about here: a client waits on those.
// At most `max_peers` buckets are kept: past that, the buckets that are full again are
// forgotten, and if none is, all of them (a peer then starts afresh with a full bucket).
// Not thread-safe: it belongs to the serving thread.
#pragma once

#include <algorithm>
#include <cstddef>
#include <cstdint>
#include <string>
#include <string_view>
#include <unordered_map>

namespace polyak::replay {

class RefusalReplies {
 public:
  explicit RefusalReplies(double burst = 8, double per_s = 1, size_t max_peers = 4096)
      : burst_(burst), per_s_(per_s), max_peers_(max_peers) {}

  // True if this refusal of `peer` at time `now` (seconds) is to be answered.
  bool admit(std::string_view peer, double now) {
    auto it = buckets_.find(std::string(peer));
    if (it == buckets_.end()) {
      if (buckets_.size() >= max_peers_) forget_full(now);
      it = buckets_.emplace(std::string(peer), Bucket{burst_, now}).first;
    }
    Bucket& b = it->second;
    b.tokens = std::min(burst_, b.tokens + (now - b.at) * per_s_);
    b.at = now;
    if (b.tokens < 1) {
      ++unanswered_;
      return false;
    }
    b.tokens -= 1;
    return true;
  }

  uint64_t unanswered() const { return unanswered_; }  // refusals admit() said no to
  size_t peers() const { return buckets_.size(); }

 private:
  struct Bucket {
    double tokens;
    double at;  // when tokens was last brought up to date
  };

  void forget_full(double now) {
    std::erase_if(buckets_, [&](const auto& kv) { return kv.second.tokens + (now - kv.second.at) * per_s_ >= burst_; });
    if (buckets_.size() >= max_peers_) buckets_.clear();
  }

  double burst_, per_s_;
  size_t max_peers_;
  std::unordered_map<std::string, Bucket> buckets_;
  uint64_t unanswered_ = 0;
};

}  // namespace polyak::replay
