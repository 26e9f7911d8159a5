// The learner's side of replay: keeps `prefetch` batches of sample requests in flight and
// assembles each training batch from the shards' replies, so the update loop finds the
// next batch already waiting.
//
// One buffer out of many shards: each batch is split over the shards in proportion to
// their selection mass (stored items for uniform selection, summed priority^alpha for
// prioritized), as last reported, by systematic sampling (B evenly spaced points with one
// random offset on the shards' cumulative shares), so shard s serves floor or ceil of
// B * share_s draws and every draw lands in shard s with probability share_s exactly. A
// draw of item i then has probability share_s * p_s(i), which is i's probability in the
// union (p_i / total) whenever the shares are current; the batch carries exactly that
// probability, so importance weights stay correct even when they are not.
//
// Rate limiting stays per shard but agrees across shards: every batch charges the shards'
// limiters B samples in all (SampleRequest.limiterCost), whatever number of draws each
// part asks for, split in proportion to the shards' sample credit (what each limiter lets
// through before its sample side waits, reported with every reply): the shard whose samples
// lag its inserts, whose insert side is next to wait, is charged most. So every limiter
// stays near the configured ratio even when the shards' sizes differ from their shares of
// the new inserts (after one of them lost data: charged by size, the smaller one's insert
// side waited for samples while the larger one's sample side waited for inserts from the
// same blocked actor, and the run stalled). With current credits a shard's sample side can
// only wait when all credits together fall below B, and then the insert sides cannot wait
// (their bound is 2 x error buffer >= B above it). Before every shard up has reported a
// finite credit, or when none has any left: by the shards' shares of all inserts.
#pragma once

#include <Eigen/Core>
#include <atomic>
#include <cstdint>
#include <memory>
#include <optional>
#include <span>
#include <string>
#include <vector>
#include <zmq.hpp>

#include "common/bus.h"
#include "common/log_limiter.h"
#include "common/rng.h"
#include "polyak/proto/replay.capnp.h"
#include "replay/shard_connections.h"
#include "replay/transition.h"

namespace polyak::replay {

struct SamplerOptions {
  std::vector<std::string> endpoints;  // one per shard
  int batch_size = 256;
  int obs_dim = 0;
  int action_dim = 0;
  int frame_bytes = 0;                 // image observations: they come as frames of this many bytes
  int prefetch = 2;                    // batches in flight
  uint64_t seed = 0;                   // for the split of batches over shards
  const bus::Security* security = nullptr;  // CURVE client; nullptr: plain
  // A shard silent this long (no reply at all; it is pinged for counters when quiet) is
  // taken for down: batches are drawn from the others until it answers again. 0: wait for
  // every shard, however long.
  double shard_timeout_s = 0;
};

class ReplaySampler {
 public:
  ReplaySampler(zmq::context_t& context, const SamplerOptions& options);
  ReplaySampler(const ReplaySampler&) = delete;
  ReplaySampler& operator=(const ReplaySampler&) = delete;

  // Fills `out` with the next batch, waiting for at most `timeout_ms`. Returns false on
  // timeout (no batch: e.g. replay below min size). Throws std::runtime_error when a shard
  // refused one of this sampler's requests (see handle_reply). Requests the batch after next.
  bool next(Batch& out, int timeout_ms);

  // Handles one reply frame from shard `shard`, as next() does with each that arrives
  // (public for fuzzing and tests, like ShardServer::serve_one). A reply that is malformed
  // or does not fit (an unknown request id, another batch size or other dims than asked,
  // NaN/Inf or out-of-range values in the batch, keys or probabilities missing, a
  // probability outside (0, 1], counters that contradict each other, a reply kind samples
  // never get) is dropped with a warning and counted in rejected_replies(), and changes
  // nothing; if it named a sample request still waiting, that request is asked again (a new
  // id, as when the shard restarts). Returns whether the reply was taken (a late answer to
  // a request asked again since counts as taken), or dropped and why. Throws
  // std::runtime_error for an error reply to a sample request still waiting or to a
  // priority update: the shard refuses what this learner asks (a misconfigured run), which
  // asking again would not change. A retryable error to a waiting sample request (it
  // expired on the shard, or the shard's bound on parked samples was reached, e.g. by a
  // flooding client) is no refusal: that part is asked again after kRetryAfterS.
  ReplyOutcome handle_reply(int shard, zmq::message_t frame);

  // Sends each shard the new priorities of the items of `batch` it served: priorities[i]
  // belongs to column i. Throws std::invalid_argument for a non-finite or negative value
  // (a diverged learner), naming it.
  void update_priorities(const Batch& batch, std::span<const double> priorities);

  // Asks every shard for its counters (answered at once, even while samples wait), so
  // env_steps() and the shards' shares advance when no sample can be served.
  void request_stats();

  // Environment steps inserted into all shards, as of the latest replies.
  uint64_t env_steps() const;
  uint64_t replay_size() const;
  double waited_seconds() const { return waited_s_; }
  uint64_t stale_priority_updates() const { return stale_updates_; }
  uint64_t reissued_requests() const { return reissued_; }
  uint64_t retried_requests() const { return retried_; }  // asked again after a retryable error
  uint64_t rejected_replies() const { return rejected_replies_; }
  // Whether `shard` is taken for down (see SamplerOptions::shard_timeout_s), and how often
  // a shard was.
  bool shard_down(int shard) const { return down_[size_t(shard)] != 0; }
  uint64_t shard_down_events() const { return down_events_; }

 private:
  struct Ticket {
    std::vector<int> counts;      // draws asked of each shard
    std::vector<double> shares;   // the share each shard had when split
    std::vector<double> costs;    // charged to each shard's rate limiter
    std::vector<uint64_t> ids;    // request id of each shard's part (kNotAsked: a shard down;
                                  // kRetrying: asked again at retry_at)
    std::vector<double> retry_at; // per shard: when a part a shard could not keep is asked again
    std::vector<std::unique_ptr<bus::InboundMessage>> replies;  // each shard's, once here
  };
  // Splits a new batch over the shards into `ticket` (reused: no allocation) and asks them.
  // `charge`: false when the batch was asked for before (split again around a shard that
  // went down): the shards' rate limiters were charged for it with the first requests,
  // which they still serve.
  void request_batch(Ticket& ticket, bool charge = true);
  // Writes each shard's share of a batch's B samples charged to the rate limiters into
  // `costs` (see the header; 0 for a shard down), `up` shards being up.
  void charge_shares(std::vector<double>& costs, size_t up) const;
  void send_request(int shard, Ticket& ticket);
  void receive(int shard);
  // The ticket whose request to `shard` with this id still waits for its reply, if any.
  std::optional<size_t> waiting_ticket(int shard, uint64_t request_id) const;
  // Checks a reply from `shard` (throws bus::BadMessage before changing anything), then
  // applies it; a sample reply is kept by its ticket. `named` is set to the ticket of the
  // waiting request a sample reply answers, once that is known.
  void apply_reply(int shard, std::unique_ptr<bus::InboundMessage>& message, std::optional<size_t>& named);
  // An error reply: a retryable one to a waiting sample request schedules it again; one to a
  // waiting request or a priority update throws std::runtime_error; others bus::BadMessage.
  void apply_error(int shard, proto::ErrorReply::Reader error);
  // A shard restarted (its incarnation changed): the requests its predecessor held died
  // with it. Asks the new one again for every part of a batch still missing.
  void reissue(int shard);
  // Pings quiet shards for their counters; takes a shard that stayed silent past the
  // timeout for down and splits the batches that waited on it again over the others.
  void watch_shards();
  // Schedules the part of ticket `k` for `shard` to be asked again (a retryable error).
  void schedule_retry(size_t k, int shard);
  // Asks again for the parts whose retry is due.
  void send_due_retries();
  static constexpr uint64_t kNotAsked = ~uint64_t{0};
  static constexpr uint64_t kRetrying = ~uint64_t{0} - 1;
  // Not at once: a shard whose bound is reached by a flood would answer just as fast.
  static constexpr double kRetryAfterS = 0.05;

  SamplerOptions options_;
  Rng rng_;
  ShardConnections connections_;
  std::vector<Ticket> tickets_;   // the `prefetch` batches in flight, a ring
  size_t oldest_ = 0;             // the ticket next() completes
  std::vector<uint64_t> incarnation_;  // of each shard, as last seen (0: not yet)
  std::vector<uint64_t> shard_inserts_, shard_size_;
  std::vector<double> shard_mass_;
  std::vector<double> shard_credit_;  // sample credit, as last reported (NaN: not yet)
  bus::MessageScratch request_scratch_{256};  // sample requests are built without allocating
  bus::MessageScratch priority_scratch_;
  std::vector<uint32_t> per_shard_;
  uint64_t next_request_id_ = 0;
  uint64_t stale_updates_ = 0;
  uint64_t reissued_ = 0;
  uint64_t rejected_replies_ = 0;
  uint64_t retried_ = 0;
  size_t retries_scheduled_ = 0;  // parts in kRetrying now
  LogLimiter dropped_warnings_, retry_warnings_;
  double waited_s_ = 0;
  std::vector<double> last_heard_, last_ping_;  // per shard: last valid reply, last stats ping
  std::vector<char> down_;
  uint64_t down_events_ = 0;
};

}  // namespace polyak::replay
