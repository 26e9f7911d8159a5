// The journal of one replay shard: a write-ahead log with group commit, the snapshots it
// coordinates (written by a forked child while the shard keeps serving: snapshot.h; marked
// by the MANIFEST: manifest.h), and recovery from both.
//
// One directory per shard, owned by one process:
//   log-<16-digit segment>.bin       the journal, in segments; records are appended
//   snapshot-<16-digit N>.bin        the whole state as of the start of segment N
//   MANIFEST                         names the current snapshot and N, the first segment
//                                    to replay after it; written last, atomically
// No MANIFEST: no snapshot, replay every segment. A snapshot the MANIFEST does not name is
// not a checkpoint (its writer died before the marker) and is ignored.
//
// Record on disk (little-endian), padded with zeros to a multiple of 8 bytes:
//   u32 magic | u32 type | u32 length | u32 crc32c(type, length, payload) | payload
// Snapshot on disk: see snapshot.h.
//
// Order at start-up:
//   1. Journal::recover(dir, ...)  loads the snapshot, replays the log, truncates a torn tail
//   2. Journal journal(dir, sync)  opens a NEW segment after the highest one on disk
// Appending to a directory that was not recovered first leaves any torn tail in a segment
// that is no longer the last one, and the next recovery refuses it.
//
// The typical snapshot:
//   const uint64_t seg = journal.rotate();          // state now = everything before seg
//   journal.start_snapshot(seg, write_table);       // forks; the child writes the state
//   ... keep serving, appending to seg, seg + 1 ...
//   journal.poll_snapshot();                        // from the event loop, now and then
// Once the child succeeded, poll_snapshot writes the MANIFEST and deletes the older
// snapshots and the segments below seg.
#pragma once

#include <sys/types.h>

#include <cstddef>
#include <cstdint>
#include <functional>
#include <optional>
#include <stdexcept>
#include <span>
#include <string>
#include <vector>

#include "replay/checkpointing/snapshot.h"

namespace polyak::replay {

// What recovery may do when the log is corrupt, and how it counts what is at stake.
struct RecoveryOptions {
  // Go on past corruption, knowingly: the log is cut at the first bad record (nothing after
  // it is replayed, even records that are still valid: replaying them over a hole would
  // leave the actors' streams with gaps no resend can fill), and what was cut is kept
  // beside it as <segment>.lost-<unix time> files. Without it, corruption throws.
  bool accept_loss = false;
  // The transitions a record holds, for the at-stake numbers (nullptr: counted as 0). It
  // sees records that passed their checksum; a payload it cannot read may throw (counted 0).
  std::function<uint64_t(uint32_t type, std::span<const std::byte>)> transitions_in;
};

// A bad record that was not a torn tail: where it is and what lies after it.
struct JournalLoss {
  std::string segment;       // the file holding the first bad record
  uint64_t offset = 0;       // its byte offset in that file
  std::string problem;       // "record checksum mismatch", ...
  uint64_t records = 0;      // valid records found after it (in it and in later segments)
  uint64_t transitions = 0;  // RecoveryOptions::transitions_in summed over those
  uint64_t bytes = 0;        // from the bad record to the end of the log
  uint64_t later_segments = 0;
};

// Thrown by recover() for a corrupt log without RecoveryOptions::accept_loss.
class JournalCorruption : public std::runtime_error {
 public:
  explicit JournalCorruption(JournalLoss loss);
  const JournalLoss& loss() const { return loss_; }

 private:
  JournalLoss loss_;
};

struct RecoveryStats {
  bool snapshot_loaded = false;
  uint64_t snapshot_segment = 0;  // N of the loaded snapshot (0: none)
  uint64_t snapshot_bytes = 0;    // state bytes given to read_state
  uint64_t segments = 0;          // log segments replayed
  uint64_t records = 0;           // records given to on_record
  uint64_t bytes = 0;             // log bytes of those records (headers and padding included)
  uint64_t truncated_bytes = 0;   // torn or corrupt tail cut off the last segment
  std::string truncated_segment;  // the file that was cut ("" if none)
  uint64_t files_removed = 0;     // .tmp leftovers, unnamed snapshots, segments below N
  std::optional<JournalLoss> loss;  // corruption cut off under accept_loss
  // No MANIFEST but snapshot files: their names (all kept on disk), and why the one loaded
  // (if any) was chosen.
  std::vector<std::string> unmarked_snapshots;
  std::string unmarked_choice;
};

struct JournalCounters {
  uint64_t records = 0;            // appended since construction
  uint64_t bytes_written = 0;      // to segment files, headers and padding included
  uint64_t buffer_writes = 0;      // write-outs because the buffer was full (no sync)
  uint64_t commits = 0;            // commit() calls that had something to make durable
  double commit_seconds = 0.0;     // total time in those commits: write + fdatasync
  double last_commit_seconds = 0.0;
  uint64_t snapshots_completed = 0;
  uint64_t snapshots_failed = 0;
  uint64_t last_snapshot_bytes = 0;   // size of the last completed snapshot file
  double last_fork_seconds = 0.0;     // the parent's pause in fork(): grows with its memory
};

// The journal of one shard directory. Not thread-safe: the shard's event loop owns it.
// Neither copied nor moved.
//
// Blocking: append() blocks only when the buffer fills (one write(), no sync); commit()
// blocks on write() + fdatasync(); start_snapshot() blocks for the fork() alone.
// Failure: I/O errors throw std::runtime_error naming the path with strerror. After a failed
// write or sync the on-disk tail is unknown, so the journal refuses all further appends
// and commits (throws); recover and reopen to continue.
class Journal {
 public:
  static constexpr uint32_t kMaxRecordBytes = 256u << 20;  // payload limit, also on reading

  // Creates `dir` if needed and opens a new segment after the highest one on disk (1 in an
  // empty directory). Call recover() first. sync = false skips the journal's fdatasync per
  // commit (records then survive a process crash, not a power loss); snapshots and the
  // MANIFEST are fsync'd either way (in the child, or once per snapshot). `buffer_bytes`
  // is preallocated; it grows only for a record bigger than itself.
  Journal(const std::string& dir, bool sync, size_t buffer_bytes = 1 << 20);
  // Commits, then waits for a snapshot in flight and finishes it (failures are logged).
  ~Journal();
  Journal(const Journal&) = delete;
  Journal& operator=(const Journal&) = delete;

  // Copies one record into the buffer. Nothing is durable until commit() returns.
  // Allocates nothing unless the record is bigger than the buffer. Throws
  // std::invalid_argument for a payload over kMaxRecordBytes.
  void append(uint32_t type, std::span<const std::byte> payload);
  // Group commit: writes out the buffer and fdatasync()s the segment once for every record
  // appended since the last commit. Acknowledge those records to clients only after it
  // returns. A no-op when nothing was appended.
  void commit();
  // Commits, closes the segment and opens the next; returns the new segment's number.
  uint64_t rotate();

  uint64_t segment() const { return segment_; }  // the segment appends go to
  const JournalCounters& counters() const { return counters_; }
  uint64_t bytes_written() const { return counters_.bytes_written; }
  uint64_t commits() const { return counters_.commits; }
  double commit_seconds() const { return counters_.commit_seconds; }
  const std::string& dir() const { return dir_; }

  // Forks. The child, which has only the calling thread, closes every inherited descriptor
  // (so it holds no ZeroMQ socket or journal fd), writes snapshot-<N>.bin.tmp via
  // write_state(sink), appends the trailer, fsyncs, renames it to snapshot-<N>.bin, fsyncs
  // the directory and exits 0; on any failure (write_state throwing included) it exits 1.
  // write_state runs in the child: it must not use ZeroMQ, spdlog, locks another thread may
  // have held at the fork, or threads; it sees memory as it was at the fork.
  // Returns the child's pid at once. Throws std::logic_error if a snapshot is in flight,
  // std::invalid_argument unless first_segment_after == segment() and nothing was appended
  // to it (records in it would be applied twice on recovery), std::runtime_error if the
  // fork fails.
  pid_t start_snapshot(uint64_t first_segment_after, std::function<void(SnapshotSink&)> write_state);
  // Non-blocking. When the child has exited successfully: writes MANIFEST atomically, then
  // deletes older snapshots and the segments below N; returns true. A failed child is
  // logged (warning) and counted, and changes nothing on disk but its .tmp file; returns
  // false. False also while the child runs or when none is in flight.
  bool poll_snapshot();
  // Blocks until the snapshot in flight (if any) ends; then as poll_snapshot().
  bool wait_snapshot();
  // start_snapshot + wait_snapshot, for shutdown. Finishes a snapshot already in flight
  // first. Throws std::runtime_error if the child failed.
  void snapshot_now(uint64_t first_segment_after, std::function<void(SnapshotSink&)> write_state);
  bool snapshot_in_flight() const { return snapshots_.in_flight(); }
  // Why the last failed snapshot failed (the child's own message when it sent one).
  const std::string& last_snapshot_error() const { return last_snapshot_error_; }

  // Loads `dir`: deletes .tmp leftovers, snapshots the MANIFEST does not name and segments
  // below its N; verifies the snapshot's trailer and checksum, then calls read_state with
  // it; then calls on_record for every record of every segment >= N, in order.
  //
  // Torn tail or corruption: a bad record at the end of the last segment with no valid
  // record after it is what a crash mid-write leaves: recovery truncates the file there
  // (and fsyncs it), logs a warning and reports it. A bad record followed by any valid one
  // (found by scanning forward, 8 bytes at a time, for the magic and a matching checksum),
  // or a bad record in an earlier segment, is corruption: acknowledged records would be
  // lost, so it throws JournalCorruption (segment, offset, records and transitions after
  // it) unless options.accept_loss (see RecoveryOptions; then logged as an error).
  //
  // No MANIFEST but snapshot files (the MANIFEST was lost, or the parent died before
  // writing it): nothing is deleted. If the log still starts at segment 1 it holds the
  // whole state and is replayed alone; otherwise the newest snapshot whose checksum holds
  // is loaded (a snapshot file exists only once its child fsync'd it whole, and N, the
  // first segment after it, is in its name) and the log from its N replayed. With none
  // intact it throws naming them. No MANIFEST, no snapshot, and a log that does not start
  // at segment 1 (its beginning is gone): throws, unless accept_loss.
  //
  // Throws std::runtime_error naming the file for a bad MANIFEST or snapshot, a snapshot
  // read_state does not consume exactly, or a missing segment. A missing `dir` recovers
  // nothing.
  static RecoveryStats recover(const std::string& dir, std::function<void(SnapshotSource&)> read_state,
                               std::function<void(uint32_t type, std::span<const std::byte>)> on_record,
                               const RecoveryOptions& options = {});

 private:
  void open_segment(uint64_t number);
  void write_buffer();
  void check_usable() const;
  // After the child exited: on success, the MANIFEST and the removal of what it made
  // obsolete; on failure, the warning and the counters.
  bool finish_snapshot(const SnapshotWriter::Outcome& outcome);
  std::string path(const std::string& name) const { return dir_ + "/" + name; }

  std::string dir_;
  bool sync_;
  int fd_ = -1;
  uint64_t segment_ = 0;
  uint64_t segment_records_ = 0;  // appended to the current segment, buffered ones included
  std::vector<std::byte> buffer_;
  size_t used_ = 0;
  bool unsynced_ = false;         // bytes written since the last fdatasync
  bool failed_ = false;
  JournalCounters counters_;
  SnapshotWriter snapshots_;
  std::string last_snapshot_error_;
};

}  // namespace polyak::replay
