// Snapshots of a shard's whole state: written by a forked child while the shard keeps
// serving, read back at recovery.
//
// On disk, snapshot-<N>.bin (N: the first log segment after the state it holds) is the
// bytes write_state gave the sink, then a 16-byte trailer (little-endian)
//   u32 magic "SNAP" | u32 crc32c(bytes) | u64 length of bytes
// It is written as snapshot-<N>.bin.tmp, fsync'd, renamed, and the directory fsync'd; it
// becomes a checkpoint only once the MANIFEST names it (manifest.h, written by the Journal).
// What the bytes mean is the state's business (Table::save, the shard's own sections).
#pragma once

#include <sys/types.h>

#include <cstddef>
#include <cstdint>
#include <functional>
#include <span>
#include <string>
#include <type_traits>
#include <vector>

namespace polyak::replay {

// Where write_state puts the state, in the forked child. Buffers, checksums and writes;
// allocates nothing (the buffer was made by the parent before the fork). Throws
// std::runtime_error when a write fails; the child then exits non-zero.
class SnapshotSink {
 public:
  SnapshotSink(const SnapshotSink&) = delete;
  SnapshotSink& operator=(const SnapshotSink&) = delete;

  void write(std::span<const std::byte> bytes);
  template <class T>
  void write_value(const T& value) {
    static_assert(std::is_trivially_copyable_v<T>);
    write(std::as_bytes(std::span<const T>(&value, 1)));
  }
  uint64_t bytes() const { return bytes_; }  // written so far

 private:
  friend class SnapshotWriter;
  SnapshotSink(int fd, std::span<std::byte> buffer) : fd_(fd), buffer_(buffer) {}
  void flush();

  int fd_;
  std::span<std::byte> buffer_;
  size_t used_ = 0;
  uint64_t bytes_ = 0;
  uint32_t crc_ = 0;
};

// What read_state reads the snapshot from, during recovery. The snapshot's checksum was
// verified before read_state is called.
class SnapshotSource {
 public:
  SnapshotSource(const SnapshotSource&) = delete;
  SnapshotSource& operator=(const SnapshotSource&) = delete;

  // Fills `out` exactly; throws std::runtime_error (naming the file) when fewer than
  // out.size() bytes of state remain.
  void read(std::span<std::byte> out);
  template <class T>
  T read_value() {
    static_assert(std::is_trivially_copyable_v<T>);
    T value;
    read(std::as_writable_bytes(std::span<T>(&value, 1)));
    return value;
  }
  uint64_t remaining() const { return remaining_; }  // state bytes not yet read

 private:
  friend uint64_t load_snapshot(const std::string&, const std::function<void(SnapshotSource&)>&);
  SnapshotSource(int fd, std::string path, uint64_t length);

  int fd_;
  std::string path_;
  uint64_t remaining_;
  std::vector<std::byte> buffer_;
  size_t pos_ = 0;
  size_t end_ = 0;
};

// Checks the trailer and the checksum of the snapshot at `path` without reading its state;
// returns the state's length. Throws std::runtime_error naming the file when either is bad.
uint64_t check_snapshot(const std::string& path);

// Checks the trailer and the checksum of the snapshot at `path`, then gives its state to
// read_state; returns the state's length in bytes. Throws std::runtime_error naming the
// file for a bad trailer or checksum, or a state read_state does not consume exactly.
uint64_t load_snapshot(const std::string& path, const std::function<void(SnapshotSource&)>& read_state);

// The forked writer of one directory's snapshots; at most one in flight. Not thread-safe:
// the shard's event loop owns it (through the Journal). Neither copied nor moved.
//
// Blocking: start() blocks for the fork() alone; poll() never blocks; wait() blocks until
// the child exits. Failure: a failed child changes nothing but its .tmp file (removed);
// finished() says why it failed.
class SnapshotWriter {
 public:
  explicit SnapshotWriter(std::string dir) : dir_(std::move(dir)) {}
  SnapshotWriter(const SnapshotWriter&) = delete;
  SnapshotWriter& operator=(const SnapshotWriter&) = delete;

  // Forks. The child, which has only the calling thread, closes every inherited descriptor
  // (so it holds no ZeroMQ socket or journal fd), writes snapshot-<N>.bin.tmp via
  // write_state(sink), appends the trailer, fsyncs, renames it to snapshot-<N>.bin, fsyncs
  // the directory and exits 0; on any failure (write_state throwing included) it exits 1.
  // write_state runs in the child: it must not use ZeroMQ, spdlog, locks another thread may
  // have held at the fork, or threads; it sees memory as it was at the fork.
  // Returns the child's pid at once. Throws std::logic_error if one is in flight,
  // std::runtime_error (FileError) if the pipe or the fork fails.
  pid_t start(uint64_t n, const std::function<void(SnapshotSink&)>& write_state);

  struct Outcome {
    bool ok = false;
    uint64_t segment = 0;  // the N of the snapshot
    std::string error;     // why it failed (the child's own message when it sent one)
  };
  // Non-blocking: the outcome once the child has exited, false while it runs or when none
  // is in flight.
  bool poll(Outcome& outcome);
  // Blocks until the child in flight (if any) exits; false when none was in flight.
  bool wait(Outcome& outcome);

  bool in_flight() const { return child_ > 0; }
  const std::string& path() const { return path_; }  // snapshot-<N>.bin of the last started
  double last_fork_seconds() const { return last_fork_seconds_; }

 private:
  [[noreturn]] void run_child(int error_pipe, const std::function<void(SnapshotSink&)>& write_state);
  Outcome finish(int status, int wait_error);

  std::string dir_;
  pid_t parent_pid_ = 0;
  pid_t child_ = -1;
  int child_errors_ = -1;         // read end of the pipe the child reports its failure on
  uint64_t segment_ = 0;
  std::string tmp_path_;          // snapshot-<N>.bin.tmp, and its final name: made before
  std::string path_;              // the fork, so the child builds no strings
  std::vector<std::byte> buffer_;  // the child's SnapshotSink buffer
  double last_fork_seconds_ = 0;
};

}  // namespace polyak::replay
