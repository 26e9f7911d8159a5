// A replay shard: one Table (with its selector), its Admission (the rate limiter and the
// requests it parks), its DeliveryStreams and, when durable, its ShardDurability (journal
// and snapshots), served over a ZeroMQ ROUTER socket. The server itself only dispatches
// requests to them and group-commits.
//
// One thread (the caller of run()) owns everything; nothing is locked. Each turn of its
// loop receives what arrived and dispatches it (inserts: validated, then the delivery
// streams decide, then admission parks them; samples: parked; priorities, hello and stats:
// applied and answered at once), lets through what the rate limiter allows (Admission::drain:
// stored inserts, answered samples), then makes the turn's journal records durable with one
// group commit and only then sends the turn's insert acknowledgements. An acknowledged
// insert is therefore on disk. A hello is committed before its welcome.
//
// Delivery: see replay/delivery_streams.h (per-actor sequence numbers, incarnations,
// duplicates and resend requests).
//
// Durability: see replay/shard_durability.h (the journal records, the snapshot cadence).
// Stored inserts, hellos, priority updates and the rate limiter's samples are journaled;
// snapshots are written by a forked child while the loop keeps serving. At start-up the
// shard restores the last snapshot and replays the journal after it; at stop (SIGTERM) it
// snapshots synchronously, so the next start reads one file.
//
// Streams belong to the client that opened them (DeliveryStreams::claim): with CURVE a hello
// or insert for another client's stream is refused, counted (refusedTakeovers) and answered
// with an ErrorReply that tells nothing about the stream. Without CURVE, a run launched by
// `polyak train` lets in only holders of its secret (common/security.h).
//
// Malformed requests (garbage bytes, wrong dimensions, NaN/Inf, values beyond the bounds,
// oversize batches, bad priorities) get an ErrorReply naming the problem and are counted; nothing is stored
// from them and the shard keeps serving. A peer that keeps sending them gets its first few
// answered, then one a second (replay/refusal_replies.h). I/O errors of the journal throw out of run().
#pragma once

#include <atomic>
#include <cstdint>
#include <functional>
#include <memory>
#include <span>
#include <string>
#include <unordered_map>
#include <vector>
#include <zmq.hpp>

#include "common/bus.h"
#include "common/frame_compression.h"
#include "common/log_limiter.h"
#include "common/rng.h"
#include "polyak/proto/replay.capnp.h"
#include "replay/admission.h"
#include "replay/delivery_streams.h"
#include "replay/rate_limiter.h"
#include "replay/refusal_replies.h"
#include "replay/shard_durability.h"
#include "replay/table.h"
#include "replay/value_bounds.h"

namespace polyak::replay {

struct ShardOptions {
  int index = 0;                  // shard number within the run
  std::string endpoint;           // where to bind (tcp://127.0.0.1:* picks a port)
  int64_t capacity = 100000;
  int obs_dim = 0;
  int action_dim = 0;
  FrameLayout frames;             // image observations: kept as frames (replay/table.h)
  int64_t min_size = 1;
  double samples_per_insert = 1.0;
  // The smallest deadlock-free buffer for the default request sizes and ratio
  // (common/rate_limit_rule.h): (max_insert_batch * samples_per_insert + max_sample_batch) / 2
  // = (4096 * 1 + 65536) / 2. Change those, and this must follow (the shard warns if not).
  double error_buffer = 34816.0;
  RateLimit rate_limit = RateLimit::kBoth;  // which side of the ratio waits
  SelectorKind selector = SelectorKind::kUniform;
  double priority_exponent = 0.6;    // alpha (prioritized only)
  uint32_t max_insert_batch = 4096;  // transitions per insert message accepted
  uint32_t max_sample_batch = 65536; // transitions per sample request accepted
  uint32_t max_pending_inserts = 4096;  // parked insert messages; beyond, inserts are refused
  SampleBounds sample_bounds;     // parked sample requests: per peer, in total, how long
  // Actor ids accepted in hellos and inserts: 0 to max_actors - 1 (the run's topology.actors;
  // the snapshot format allows at most 2^24 streams).
  uint32_t max_actors = 1u << 24;
  std::string data_dir;           // journal + snapshots; empty: not durable
  bool sync = true;               // fdatasync each group commit (off: page cache only)
  double snapshot_every_s = 60;   // seconds between snapshots (durable only)
  bool accept_loss = false;       // start past a corrupt journal, losing its tail (shard_durability.h)
  uint64_t seed = 0;
  ValueBounds bounds;             // magnitudes an insert may carry (default: unchecked beyond finite)
  bus::Security* security = nullptr;  // CURVE server (common/security.h); nullptr: plain
};

struct ShardCounters {
  uint64_t insert_batches = 0;
  uint64_t sample_batches = 0;
  uint64_t samples = 0;
  uint64_t rejected = 0;
  uint64_t rejected_values = 0;   // of those: inserts with a value beyond ShardOptions::bounds
  uint64_t refused_takeovers = 0;  // hellos and inserts for a stream another client claimed
  uint64_t unanswered_refusals = 0;  // refusals not answered: their peer's reply budget was spent
  uint64_t duplicates = 0;
  uint64_t resent_while_parked = 0;  // resends of a batch still parked: not duplicates
  uint64_t refused_samples = 0;      // over a bound on parked samples (also in rejected)
  uint64_t expired_samples = 0;      // parked past sample_bounds.timeout_s
  uint64_t resend_requests = 0;
  uint64_t priority_updates = 0;
  uint64_t stale_updates = 0;
  uint64_t snapshots = 0;
  uint64_t recovered_items = 0;
  double insert_blocked_s = 0;
  double sample_blocked_s = 0;
  double max_snapshot_pause_s = 0;
};

class ShardServer {
 public:
  // Restores the durable state (if data_dir holds one) and binds. Throws
  // std::runtime_error if it cannot bind or the stored state is corrupt or does not fit
  // the options (other capacity, dims or selector).
  ShardServer(zmq::context_t& context, const ShardOptions& options);
  ShardServer(const ShardServer&) = delete;
  ShardServer& operator=(const ShardServer&) = delete;

  const std::string& endpoint() const { return endpoint_; }

  // Serves until `stop` becomes true (checked at least every 50 ms), then, if durable,
  // writes a final snapshot. `every_second`, if set, gets the counters once a second.
  using StatsCallback = std::function<void(const proto::ReplayStats::Reader&)>;
  void run(const std::atomic<bool>& stop, const StatsCallback& every_second = {});

  // One turn of run() for one request, as if `frame` had arrived from `identity`: handled,
  // parked requests retried, journal committed, acknowledgements sent (a reply to an
  // identity nobody connected from is dropped). For fuzzing and tests.
  void serve_one(zmq::message_t identity, zmq::message_t frame);

  const Table& table() const { return table_; }
  const ShardCounters& counters() const { return counters_; }
  const RateLimiter& limiter() const { return admission_.limiter(); }

 private:
  void handle(zmq::message_t identity, zmq::message_t frame);
  // `client`: the sender's authenticated identity (the ZAP User-Id of its connection).
  void handle_insert(zmq::message_t& identity, std::string_view client, std::unique_ptr<bus::InboundMessage>& message,
                     proto::TransitionBatch::Reader batch);
  void handle_sample(zmq::message_t& identity, proto::SampleRequest::Reader sample);
  void handle_hello(const zmq::message_t& identity, std::string_view client, bus::InboundMessage& message,
                    proto::Hello::Reader hello);
  // Refuses (counted, ErrorReply) a `kind` request from `client` for a stream another client claimed.
  bool refuse_takeover(const zmq::message_t& identity, std::string_view client, const char* kind, uint32_t actor,
                       uint64_t sequence);
  void handle_priorities(const zmq::message_t& identity, bus::InboundMessage& message,
                         proto::PriorityUpdate::Reader update);
  // Lets through what admission parked and the rate limiter now allows.
  void drain_pending();
  // Stores a validated insert batch and records its stream position.
  void store(proto::TransitionBatch::Reader batch);
  // Applies validated priorities; returns {updated, stale}.
  std::pair<uint32_t, uint32_t> apply_priorities(proto::PriorityUpdate::Reader update);
  void answer_sample(const zmq::message_t& identity, uint64_t request_id, uint32_t count, double cost);
  // check_batch with this shard's dims and frames, compressed frames decompressed to be checked.
  std::string check_insert(proto::TransitionBatch::Reader batch);
  // Image tables: the drawn transitions' frames and indices into a sample reply's batch.
  void put_frames(proto::TransitionBatch::Builder batch, std::span<const int64_t> slots);
  void answer_stats(const zmq::message_t& identity);
  void fill_stats(proto::ReplayStats::Builder s) const;
  // Answers a request with an ErrorReply; its warning is rate-limited per request kind. A
  // refusal that is not retryable is answered only within its peer's RefusalReplies budget.
  void reply_error(const zmq::message_t& identity, const std::string& kind, const std::string& reason,
                   uint32_t actor = 0, uint64_t sequence = 0, uint64_t request_id = 0, bool retryable = false);
  // Refuses a sample request over a bound of admission's, naming it; true if refused.
  bool refuse_over_bound(const zmq::message_t& identity, uint64_t request_id);
  // Answers the samples parked past the timeout with a retryable error, and drops them.
  void expire_samples();
  // Why actor id `actor` is not allowed, or "".
  std::string actor_problem(uint32_t actor) const;
  void queue_ack(const zmq::message_t& identity, uint32_t actor, uint64_t sequence, bool duplicate);
  // Group commit: makes this turn's journal records durable, then sends its acks.
  void commit_and_acknowledge();
  // If durable: a snapshot when one is due (final: at stop, always and synchronously).
  void maybe_snapshot(bool final);
  void send(const zmq::message_t& identity, capnp::MessageBuilder& reply);

  ShardOptions options_;
  zmq::socket_t socket_;
  std::string endpoint_;
  Table table_;
  Admission admission_;
  DeliveryStreams streams_;
  Rng rng_;
  std::unique_ptr<ShardDurability> durability_;  // null: not durable
  struct Ack {
    zmq::message_t identity;
    uint32_t actor;
    uint64_t sequence;
    bool duplicate;
  };
  std::vector<Ack> acks_;            // this turn's, sent after the group commit
  std::vector<int64_t> slots_;       // sample scratch
  std::vector<double> probabilities_;
  std::vector<uint64_t> frame_ids_;  // image tables: a reply's frames, for put_frames
  std::unique_ptr<FrameDecompressor> decompressor_;  // image tables: inserts' compressed frames
  bus::MessageScratch reply_scratch_;
  ShardCounters counters_;
  std::unordered_map<std::string, LogLimiter> warnings_;  // per request kind (a handful)
  RefusalReplies refusal_replies_;
  double started_;
  uint64_t incarnation_;          // random: tells clients this process from its predecessors
};

}  // namespace polyak::replay
