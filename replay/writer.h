// The actors' side of replay: buffers transitions into insert messages and routes them to
// the shards (round robin, or every batch of an actor to one shard), keeping at most
// `max_in_flight` unacknowledged messages per shard. When the next shard's window is full
// the writer is `blocked()`: the caller waits in wait() (which collects acknowledgements)
// before adding more. This is how the shards' rate limiters slow actors down.
//
// Nothing acknowledged is lost, and nothing unacknowledged is forgotten: each in-flight
// message is kept (bounded by the window) until its shard acknowledges it, and resent in
// order when the shard asks (it restarted and expects an earlier sequence) or when the
// shard has been silent for `resend_after_s` (the connection dropped). Every (actor,
// shard) pair numbers its batches 0, 1, 2, ... so the shard can tell a resend from a gap.
// A writer first says hello to every shard with its incarnation (random per process) and
// waits for the welcome before inserting there: a restarted actor continues its stream
// where its predecessor left it.
#pragma once

#include <atomic>
#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <deque>
#include <memory>
#include <optional>
#include <string>
#include <string_view>
#include <vector>
#include <zmq.hpp>

#include <capnp/message.h>

#include "common/bus.h"
#include "common/frame_compression.h"
#include "common/log_limiter.h"
#include "polyak/proto/replay.capnp.h"
#include "replay/shard_connections.h"
#include "replay/table.h"

namespace polyak::replay {

struct WriterOptions {
  std::vector<std::string> endpoints;  // one per shard
  uint32_t actor_id = 0;
  int obs_dim = 0;
  // Image observations: stacks of obs_dim / frame_bytes frames (values 0..255, handed to
  // add() as floats), sent as the batch's distinct frames; 0: float observations.
  int frame_bytes = 0;
  bool compress_frames = true;         // images: the frames as one zstd frame (replay.compress_frames)
  int action_dim = 0;
  int send_batch = 16;
  int max_in_flight = 4;               // unacknowledged messages per shard
  Routing routing = Routing::kRoundRobin;  // replay.routing (common/config_enums.h)
  double resend_after_s = 1.0;         // resend unacknowledged messages after this silence
  std::string ledger_path;             // if set: a CSV line per acknowledged batch
  const bus::Security* security = nullptr;  // CURVE client; nullptr: plain
};

class ReplayWriter {
 public:
  // Throws std::invalid_argument for no endpoints or bad sizes.
  ReplayWriter(zmq::context_t& context, const WriterOptions& options);
  ~ReplayWriter();
  ReplayWriter(const ReplayWriter&) = delete;
  ReplayWriter& operator=(const ReplayWriter&) = delete;

  // Appends a transition; requires !blocked(). Sends when a batch is full and the next
  // shard has room, otherwise the full batch waits until wait() finds room.
  void add(const TransitionView& t);
  // True while a full batch waits for a shard's acknowledgements.
  bool blocked() const { return buffered_ == options_.send_batch; }
  // Collects acknowledgements for up to `timeout_ms` (0: only what has arrived), resends
  // what a shard asked for or left unanswered too long, and sends a waiting batch if there
  // is room now. Throws std::runtime_error if a shard rejected a batch (a bug: the actor
  // produced invalid data, or a misconfigured run).
  void wait(int timeout_ms);

  // Handles one reply frame from shard `shard`, as wait() does with each that arrives
  // (public for fuzzing and tests, like ShardServer::serve_one). A reply that is malformed
  // or does not fit this writer (another actor id, an acknowledgement or resend request for
  // a batch never sent, a reply before the welcome, a reply kind inserts never get) is
  // dropped with a warning and counted in rejected_replies(), and changes nothing: what it
  // was about is resent after resend_after_s of silence. Returns whether the reply was taken
  // or dropped, and why. Throws std::runtime_error, like wait(), when the shard refused one
  // of the batches in flight.
  ReplyOutcome handle_reply(int shard, zmq::message_t frame);

  // Sends whatever is buffered (a partial batch at the end of an actor's budget) and waits
  // until every message is acknowledged, or `stop` is set.
  void flush(const std::atomic<bool>& stop);
  int in_flight() const;

  uint64_t sent_batches() const;
  uint64_t sent_bytes() const { return sent_bytes_; }  // of the insert messages sent (resends not counted)
  // Whether every shard has answered hello; then, the transitions of this actor id that
  // earlier processes stored (0 for a new run: a restarted actor continues from there).
  bool welcomed() const;
  uint64_t previous_transitions() const;
  uint64_t shard_inserts(int shard) const { return shards_[shard].shard_inserts; }
  uint64_t acknowledged_transitions() const;
  uint64_t resent_batches() const { return resent_; }
  // Acknowledged batches a shard later reported lost (it came back without its journal).
  uint64_t lost_batches() const { return lost_batches_; }
  double blocked_seconds() const { return blocked_s_; }
  // Replies dropped by handle_reply.
  uint64_t rejected_replies() const { return rejected_replies_; }

 private:
  // An insert message, built in place and sent as it is: capnp builds it in `words` (after
  // the one-word segment table) while transitions are added, ZeroMQ sends those bytes
  // without a copy (zmq_msg_init_data), and the writer keeps them for resending until the
  // shard acknowledges them. `refs` counts the writer's own reference (1 while it lives) and
  // ZeroMQ's, released by its free callback on its I/O thread: a frame is built anew only
  // when acknowledged (or never sent) and released by ZeroMQ, and whoever drops the last
  // reference deletes it (the writer may go first: an inproc peer can still hold a frame).
  // Frames are recycled: none is allocated once the windows are full.
  struct Frame {
    explicit Frame(size_t words);
    kj::Array<capnp::word> words;                        // zero wherever no message is
    std::optional<capnp::MallocMessageBuilder> message;  // over words[1..]; destroying it re-zeroes them
    proto::TransitionBatch::Builder batch{nullptr};
    // Where add() writes: the lists' values inside `words`.
    float* obs = nullptr;
    float* next_obs = nullptr;
    float* actions = nullptr;
    float* rewards = nullptr;
    float* discounts = nullptr;
    capnp::List<bool>::Builder terminated{nullptr};
    capnp::List<bool>::Builder truncated{nullptr};
    uint32_t* obs_frames = nullptr;   // image observations: the stacks' frame indices
    uint32_t* next_frames = nullptr;
    size_t size_bytes = 0;                               // of the sealed message, table included
    std::atomic<int> refs{1};
  };
  static void release(Frame* frame);
  struct InFlight {
    uint64_t sequence;
    uint32_t count;
    Frame* frame;  // the message as sent, for resending
  };
  struct Shard {
    bool welcomed = false;          // the shard answered hello: next_sequence is known
    uint64_t previous_transitions = 0;  // this actor id's, stored there before this process
    uint64_t next_sequence = 0;
    std::deque<InFlight> unacked;   // oldest first
    double last_heard = 0;          // last reply, or last (re)send
    uint64_t shard_inserts = 0;
    uint64_t acked_transitions = 0;
    uint64_t last_resend_from = UINT64_MAX;
    double last_resend_at = -1;
  };

  bool try_send(bool partial = false);
  void receive(int shard);
  // The part of handle_reply after decoding: throws bus::BadMessage before changing anything.
  void apply_reply(int shard, proto::ReplayReply::Reader reply);
  // apply_reply's insertAck and resend cases (the actor id checked): throw bus::BadMessage
  // before changing anything.
  void take_ack(int shard, proto::InsertAck::Reader ack);
  void take_resend(int shard, proto::ResendRequest::Reader resend);
  void resend(int shard, uint64_t from_sequence);
  void resend_silent();
  void hello(int shard);
  void renumber(int shard, uint64_t from, uint64_t oldest);

  WriterOptions options_;
  std::vector<Shard> shards_;
  ShardConnections connections_;
  int next_shard_ = 0;
  uint64_t resent_ = 0;
  uint64_t sent_bytes_ = 0;
  uint64_t lost_batches_ = 0;
  uint64_t rejected_replies_ = 0;
  LogLimiter dropped_warnings_;  // a shard (or an impostor) answering garbage must not flood the log
  double blocked_s_ = 0;
  std::FILE* ledger_ = nullptr;
  uint64_t incarnation_;
  // The batch being filled, transition-major.
  int buffered_ = 0;
  // Frames: every one this writer made, and those free to build the next batch in.
  Frame* take_frame();
  // The batch being filled: a frame whose message has lists for a whole send_batch.
  void start_batch();
  Frame* copy_frame(const Frame& source, uint32_t count);
  // Sets the sequence, the count and the segment table: the frame's bytes are the message
  // to send.
  void seal(Frame& frame, uint64_t sequence, uint32_t count);
  // A ZeroMQ message over the frame's bytes (no copy), holding a reference to it.
  zmq::message_t frame_message(Frame& frame);
  size_t frame_words_;
  std::vector<Frame*> frames_;  // each holds the writer's reference
  // Image observations: the distinct frames of the batch being filled, with their checksums
  // (to find a frame seen before), until the batch is full and they go into its message.
  int stack_ = 1;
  std::vector<uint8_t> batch_frames_;
  std::vector<uint32_t> batch_frame_sums_;
  uint32_t batch_frame_count_ = 0;
  std::vector<uint8_t> frame_scratch_;
  // The index of this frame of values 0..255 among the batch's, adding it if it is new.
  uint32_t batch_frame(std::span<const float> values);
  // Writes a stack's frame indices for transition i.
  void add_frames(std::span<const float> observation, uint32_t* indices);
  // The batch's distinct frames into the message being built (compressed, as the options say).
  void write_frames(proto::TransitionBatch::Builder batch);
  std::unique_ptr<FrameCompressor> compressor_;
  std::vector<Frame*> free_frames_;
  Frame* building_ = nullptr;
};

}  // namespace polyak::replay
