// Admission of a shard's inserts and samples past its rate limiter (replay/rate_limiter.h).
//
// A request the limiter holds back is parked, FIFO per side; drain() lets parked requests
// through, oldest first, inserts then samples, again and again until neither side can
// proceed (a stored insert may free a sample and the reverse). Order within a side is
// arrival order: a parked insert is never overtaken by a later one of the same shard.
// Inserts are parked with their message (up to `max_pending_inserts` of them: beyond,
// full() says refuse); samples with what answering them needs.
//
// Nothing here blocks; the shard server's event loop owns it (not thread-safe) and calls
// drain() once per turn and after each request. Blocked time is measured per request
// (arrival to release) and summed per side.
#pragma once

#include <cstdint>
#include <deque>
#include <memory>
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

class Admission {
 public:
  Admission(RateLimiter limiter, uint32_t max_pending_inserts)
      : limiter_(limiter), max_pending_inserts_(max_pending_inserts) {}
  Admission(const Admission&) = delete;
  Admission& operator=(const Admission&) = delete;

  RateLimiter& limiter() { return limiter_; }
  const RateLimiter& limiter() const { return limiter_; }

  // Whether a new insert must be refused: max_pending_inserts already wait.
  bool full() const { return pending_inserts_.size() >= max_pending_inserts_; }
  // Parks requests until drain() lets them through (even one the limiter would let through
  // now: drain decides, so that order holds). park_insert requires !full().
  void park_insert(PendingInsert insert);
  void park_sample(PendingSample sample);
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
  size_t pending_bytes() const { return pending_bytes_; }  // of the parked insert messages
  double insert_blocked_seconds() const { return insert_blocked_s_; }
  double sample_blocked_seconds() const { return sample_blocked_s_; }

 private:
  RateLimiter limiter_;
  uint32_t max_pending_inserts_;
  std::deque<PendingInsert> pending_inserts_;
  std::deque<PendingSample> pending_samples_;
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
      pending_samples_.pop_front();
      progress = true;
    }
  }
}

}  // namespace polyak::replay
