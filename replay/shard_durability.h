// The durable side of a replay shard: its data directory's SETTINGS, its Journal and the
// records the shard writes there, the snapshot cadence, and the restore at start-up. The
// generic machinery (log segments, forked snapshot writer, MANIFEST) is
// replay/checkpointing/; what a snapshot holds is replay/shard_snapshot.h.
//
// Journal records (framed by replay/checkpointing/journal.h), by type:
//   1 insert      the insert request frame as received
//   2 priorities  the priority update frame as received
//   3 samples     the rate limiter's samples so far (f64)
//   4 hello       the hello request frame as received
// Requests are journaled as received, so that replaying one does what serving it did. The
// samples record lets a restarted shard's rate limiter resume where this one was (else the
// learner would have to redo the samples since the last snapshot).
//
// Snapshots: every `snapshot_every_s`, or sooner once the journal since the last snapshot
// has grown to twice the table, the journal rotates and a forked child writes the whole
// state while the loop keeps serving; at stop, one synchronous snapshot, so the next start
// reads one file.
//
// Not thread-safe: the shard's event loop owns it, with the table, limiter and streams it
// refers to (they must outlive it). I/O errors of the journal throw std::runtime_error.
#pragma once

#include <cstdint>
#include <functional>
#include <memory>
#include <span>
#include <string>

#include "polyak/proto/replay.capnp.h"
#include "replay/checkpointing/journal.h"
#include "replay/selectors/selector.h"

namespace polyak::replay {

class DeliveryStreams;
class RateLimiter;
class Table;

struct DurabilityOptions {
  std::string data_dir;          // journal, snapshots, MANIFEST, SETTINGS
  bool sync = true;              // fdatasync each commit (off: page cache only)
  double snapshot_every_s = 60;  // seconds between snapshots
  SelectorKind selector = SelectorKind::kUniform;  // in SETTINGS: the table cannot tell
  int shard_index = 0;           // names the shard in log lines
  // Start past a corrupt journal, losing what follows the bad record (RecoveryOptions of
  // replay/checkpointing/journal.h); without it such a shard refuses to start.
  bool accept_loss = false;
};

class ShardDurability {
 public:
  // What replaying a journaled insert or priority update does to the shard: what serving
  // it did (the counters included). Hellos and samples go to the streams and the limiter.
  struct Redo {
    std::function<void(proto::TransitionBatch::Reader)> store;  // an insert not in the snapshot
    std::function<void(proto::PriorityUpdate::Reader)> apply_priorities;
  };

  // Checks or writes SETTINGS, restores the last snapshot into table, limiter and streams,
  // replays the journal after it, then opens a new journal segment. Throws
  // std::runtime_error if the stored state is corrupt (a record holding another request
  // than its type says included; JournalCorruption, naming the segment, the offset and the
  // transitions at stake, for a corrupt log unless accept_loss) or does not fit (other
  // capacity, dims or selector). What recovery lost or could not explain (accepted
  // corruption, a torn tail, snapshots without a MANIFEST) is logged once with numbers.
  ShardDurability(const DurabilityOptions& options, Table& table, RateLimiter& limiter, DeliveryStreams& streams,
                  const Redo& redo);
  ShardDurability(const ShardDurability&) = delete;
  ShardDurability& operator=(const ShardDurability&) = delete;

  // Append a record; nothing is durable until commit(). Allocate nothing (Journal::append).
  void record_insert(std::span<const std::byte> request);
  void record_priorities(std::span<const std::byte> request);
  // Appends the hello and commits it at once: the welcome must wait for it, or a restarted
  // shard could hand the stream back to the predecessor. Blocks on write + fdatasync.
  void record_hello(std::span<const std::byte> request);
  // Group commit: a samples record if the limiter sampled since the last one, then every
  // record since the last commit made durable. Acknowledge them only after it returns.
  // Blocks on write + fdatasync (none when nothing was appended).
  void commit();

  // Each turn of the loop: finishes a snapshot whose child has exited, and starts the next
  // when one is due. Blocks only for the rotation and the fork.
  void maybe_snapshot();
  // At stop: a snapshot written before it returns. Throws std::runtime_error if it failed.
  void final_snapshot();

  const Journal& journal() const { return *journal_; }
  uint64_t snapshots() const { return snapshots_; }                  // completed since start
  double max_snapshot_pause_s() const { return max_snapshot_pause_s_; }  // longest rotate + fork

 private:
  void replay_record(uint32_t type, std::span<const std::byte> payload, const Redo& redo);
  void report(const RecoveryStats& r) const;
  // Runs in the snapshot child (replay/shard_snapshot.h).
  void write_state(SnapshotSink& sink) const;

  DurabilityOptions options_;
  Table& table_;
  RateLimiter& limiter_;
  DeliveryStreams& streams_;
  std::unique_ptr<Journal> journal_;  // opened once recovery is done (journal.h's order)
  double journaled_samples_ = 0;      // limiter samples as of the last samples record
  double last_snapshot_;              // when the last snapshot started
  uint64_t journal_bytes_at_snapshot_ = 0;
  uint64_t snapshots_ = 0;
  double max_snapshot_pause_s_ = 0;
};

}  // namespace polyak::replay
