// The shard's side of reliable delivery: one stream of insert batches per actor, numbered
// 0, 1, 2, ... by the actor's writer (replay/writer.h).
//
// An actor process starts by saying hello with its incarnation (a random number); the
// welcome tells it where its stream stands, so a restarted actor continues its
// predecessor's numbering, and inserts still in flight from the predecessor are refused.
// An insert with the next expected sequence is accepted; one below it is a duplicate (a
// resend): acknowledged again, stored once; one above it means earlier batches were lost in
// transit (the shard restarted): the shard asks the writer to resend from the sequence it
// expects.
//
// A stream belongs to the client that opened it (claim()): its authenticated identity, the
// ZAP User-Id of the connection (CURVE: the client's public key). Another client's hello or
// insert for it is refused, so an allowed client cannot end another's stream; a restarted
// actor (same key, new incarnation) still takes its own over.
//
// Per stream: `stored`, the next sequence stored (durable state, in snapshots), and
// `accepted`, the next sequence accepted (stored, or parked on the rate limiter). This class
// decides; the shard server acts (replies, parks, stores). It never blocks and does not
// fail but for corrupt snapshots. Not thread-safe: the shard's event loop owns it.
#pragma once

#include <cstddef>
#include <cstdint>
#include <string>
#include <string_view>
#include <unordered_map>

namespace polyak::replay {

class SnapshotSink;
class SnapshotSource;

class DeliveryStreams {
 public:
  struct Stream {
    uint64_t stored = 0;       // next sequence stored
    uint64_t accepted = 0;     // next sequence accepted (stored or parked)
    uint64_t incarnation = 0;  // of the actor process that owns the stream (0: not yet known)
    uint64_t transitions = 0;  // stored from this actor
  };

  // What to do with a (valid) insert batch.
  enum class Verdict {
    kNext,          // the next expected batch: accept it (then call accept())
    kStoredBefore,  // a resend of a stored batch: acknowledge it again, store nothing
    kParked,        // a resend of a batch still parked: the parked copy will be acknowledged
    kGap,           // earlier batches never arrived: ask for a resend from `expected`
    kForeign,       // the stream belongs to another incarnation (`owner`): refuse
  };
  struct Decision {
    Verdict verdict;
    uint64_t expected = 0;  // kGap: the sequence to resend from
    uint64_t owner = 0;     // kForeign: the incarnation that owns the stream
  };

  // Decides about batch `sequence` of `actor` from writer `incarnation`. Unless the verdict
  // is kForeign, the stream becomes that incarnation's (as a hello would make it).
  Decision classify(uint32_t actor, uint64_t sequence, uint64_t incarnation);
  // The batch classify() called kNext was accepted (stored or parked).
  void accept(uint32_t actor) { ++streams_[actor].accepted; }
  // Batch `sequence` of `actor`, `count` transitions, was stored. A predecessor's parked
  // batch stored after its successor's hello keeps the successor's incarnation.
  void stored(uint32_t actor, uint64_t sequence, uint64_t incarnation, uint32_t count);
  // Whether batch `sequence` of `actor` is stored already (journal replay after a snapshot).
  bool stored_before(uint32_t actor, uint64_t sequence) { return sequence < streams_[actor].stored; }

  struct Welcome {
    uint64_t next_sequence;  // where the writer continues
    uint64_t transitions;    // this actor id's, stored so far
    bool changed;            // the stream was new or had another incarnation (worth journaling)
  };
  // A hello from `actor`'s process `incarnation`: the stream becomes its own.
  Welcome hello(uint32_t actor, uint64_t incarnation);

  // Whether `client` (a connection's User-Id; "" without authentication) may speak for
  // `actor`'s stream: true if the stream is unclaimed (it becomes `client`'s) or already
  // `client`'s. Claims are not in snapshots or the journal (hellos carry no key): after a
  // shard restart the first client to speak for a stream (its writer's next insert, which
  // comes within a second) claims it. Allocates only on a stream's first claim.
  bool claim(uint32_t actor, std::string_view client);

  size_t size() const { return streams_.size(); }
  // Bytes the streams take, roughly: a hash-map node each (pointer, key, stream) and a bucket.
  size_t memory_bytes() const { return streams_.size() * (sizeof(void*) * 2 + 8 + sizeof(Stream)); }
  const Stream* find(uint32_t actor) const;

  // Snapshots: one 32-byte record per stream (u32 actor, u32 0, u64 stored, u64
  // incarnation, u64 transitions), in no particular order; the count is the caller's (the
  // shard's snapshot header holds it). Restored streams have accepted = stored (parked
  // batches were never stored; their writers resend them). restore throws
  // std::runtime_error for a count above 2^24 (a corrupt snapshot).
  void save(SnapshotSink& sink) const;
  void restore(SnapshotSource& source, uint64_t count);

 private:
  std::unordered_map<uint32_t, Stream> streams_;
  std::unordered_map<uint32_t, std::string> owners_;  // actor -> the client that claimed its stream
};

}  // namespace polyak::replay
