// Admission of a shard's inserts and samples past its rate limiter (replay/rate_limiter.h).
//
// A request the limiter holds back is parked, FIFO per side; drain() lets parked requests
// through, oldest first, inserts then samples, again and again until neither side can
// proceed (a stored insert may free a sample and the reverse). Order within a side is
// arrival order: a parked insert is never overtaken by a later one of the same shard.
// Inserts are parked with their message (up to `max_pending_inserts` of them: beyond,
// full() says refuse); samples with what answering them needs, bounded per peer (the
// sender's routing identity) and in total by SampleBounds: sample_refusal() says why a new
// one must be refused, and expire_samples() drops those parked longer than the timeout.
// A ROUTER socket tells nobody when one identity disconnects (a socket monitor names file
// descriptors, not identities), so the timeout is what frees the requests of a peer that
// went away; the learner's sampler asks again for one that expired (replay/sampler.h).
//
// Nothing here blocks; the shard server's event loop owns it (not thread-safe) and calls
// drain() once per turn and after each request. Blocked time is measured per request
// (arrival to release) and summed per side.
#pragma once

#include <cstdint>
#include <deque>
#include <memory>
#include <string>
#include <string_view>
#include <unordered_map>
#include <zmq.hpp>

#include "common/bus.h"
#include "common/clock.h"
#include "replay/rate_limiter.h"

namespace polyak::replay {

struct PendingInsert {
  zmq::message_t identity;                        // of the sender's socket, for the ack
  std::unique_ptr<bus::InboundMessage> message;   // the validated insert request
  uint32_t actor;
  uint64_t sequence;
  uint32_t count;                                 // transitions
  double since;                                   // arrival (now_seconds())
};

struct PendingSample {
  zmq::message_t identity;
  uint64_t request_id;
  uint32_t count;  // draws
  double cost;     // charged to the rate limiter
  double since;
};

// Bounds of the parked sample requests (the shard's options, from the run's config).
struct SampleBounds {
  uint32_t per_peer = 64;    // parked requests of one routing identity
  uint32_t total = 4096;     // parked requests of all peers
  double timeout_s = 30;     // a request parked longer is dropped (expired)
};

class Admission {
 public:
  Admission(RateLimiter limiter, uint32_t max_pending_inserts, SampleBounds sample_bounds = {})
      : limiter_(limiter), max_pending_inserts_(max_pending_inserts), sample_bounds_(sample_bounds) {}
  Admission(const Admission&) = delete;
  Admission& operator=(const Admission&) = delete;

  RateLimiter& limiter() { return limiter_; }
  const RateLimiter& limiter() const { return limiter_; }

  // Whether a new insert must be refused: max_pending_inserts already wait.
  bool full() const { return pending_inserts_.size() >= max_pending_inserts_; }
  // Parks requests until drain() lets them through (even one the limiter would let through
  // now: drain decides, so that order holds). park_insert requires !full().
  void park_insert(PendingInsert insert);
  // park_sample requires sample_refusal(identity) == kNone.
  void park_sample(PendingSample sample);

  enum class SampleRefusal { kNone, kPeer, kTotal };
  // Whether a new sample request from `identity` must be refused: that peer has
  // sample_bounds().per_peer parked already (kPeer), or all peers have .total (kTotal).
  SampleRefusal sample_refusal(const zmq::message_t& identity) const;
  const SampleBounds& sample_bounds() const { return sample_bounds_; }
  // Drops the samples parked longer than sample_bounds().timeout_s at `now`, oldest first,
  // calling expired(PendingSample&) for each (to answer it); returns how many.
  template <class Expired>
  size_t expire_samples(double now, Expired&& expired);
  // A resend of parked insert (actor, sequence) from another socket: the ack goes there.
  void redirect(uint32_t actor, uint64_t sequence, const zmq::message_t& identity);

  // Lets parked requests through while the limiter allows, oldest first per side, until
  // neither side moves: store(PendingInsert&) must store the insert and record it with the
  // limiter; answer(PendingSample&) must answer the sample and record its cost. `stored()`
  // gives the table's size, which storing changes. Allocates nothing.
  template <class Stored, class Store, class Answer>
  void drain(Stored&& stored, Store&& store, Answer&& answer);

  size_t pending_inserts() const { return pending_inserts_.size(); }
  size_t pending_samples() const { return pending_samples_.size(); }
  size_t sample_peers() const { return sample_peers_; }  // identities with samples parked
  size_t pending_bytes() const { return pending_bytes_; }  // of the parked insert messages
  // Of the parked samples (their identities counted as a word each) and their peers' counts.
  size_t parked_sample_bytes() const {
    return pending_samples_.size() * (sizeof(PendingSample) + 8) + samples_of_peer_.size() * 64;
  }
  double insert_blocked_seconds() const { return insert_blocked_s_; }
  double sample_blocked_seconds() const { return sample_blocked_s_; }

 private:
  RateLimiter limiter_;
  uint32_t max_pending_inserts_;
  std::deque<PendingInsert> pending_inserts_;
  // Counts a parked sample's leaving against its peer.
  void forget_sample(const PendingSample& sample);

  SampleBounds sample_bounds_;
  std::deque<PendingSample> pending_samples_;
  struct IdentityHash {
    using is_transparent = void;
    size_t operator()(std::string_view s) const { return std::hash<std::string_view>{}(s); }
  };
  std::unordered_map<std::string, uint32_t, IdentityHash, std::equal_to<>> samples_of_peer_;  // parked per identity
  size_t sample_peers_ = 0;  // entries of samples_of_peer_ above 0
  size_t pending_bytes_ = 0;
  double insert_blocked_s_ = 0;
  double sample_blocked_s_ = 0;
};

template <class Stored, class Store, class Answer>
void Admission::drain(Stored&& stored, Store&& store, Answer&& answer) {
  bool progress = true;
  while (progress) {
    progress = false;
    while (!pending_inserts_.empty() && limiter_.can_insert(pending_inserts_.front().count)) {
      PendingInsert& p = pending_inserts_.front();
      insert_blocked_s_ += now_seconds() - p.since;
      store(p);
      pending_bytes_ -= p.message->size_bytes();
      pending_inserts_.pop_front();
      progress = true;
    }
    while (!pending_samples_.empty() && limiter_.can_sample(pending_samples_.front().cost, stored())) {
      PendingSample& p = pending_samples_.front();
      sample_blocked_s_ += now_seconds() - p.since;
      answer(p);
      forget_sample(p);
      pending_samples_.pop_front();
      progress = true;
    }
  }
}

template <class Expired>
size_t Admission::expire_samples(double now, Expired&& expired) {
  size_t n = 0;
  // Parked in arrival order, so the oldest are at the front.
  while (!pending_samples_.empty() && now - pending_samples_.front().since > sample_bounds_.timeout_s) {
    PendingSample& p = pending_samples_.front();
    expired(p);
    forget_sample(p);
    pending_samples_.pop_front();
    ++n;
  }
  return n;
}

}  // namespace polyak::replay
