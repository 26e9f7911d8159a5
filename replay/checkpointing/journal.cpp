#include "replay/checkpointing/journal.h"

#include <fcntl.h>
#include <sys/mman.h>
#include <sys/stat.h>
#include <unistd.h>

#include <fmt/format.h>
#include <fmt/ranges.h>
#include <spdlog/spdlog.h>

#include <algorithm>
#include <bit>
#include <cerrno>
#include <cstring>
#include <ctime>
#include <filesystem>
#include <fstream>
#include <memory>
#include <optional>
#include <stdexcept>

#include "common/atomic_file.h"
#include "common/clock.h"
#include "common/crc32c.h"
#include "replay/checkpointing/manifest.h"
#include "replay/checkpointing/shard_directory.h"

namespace polyak::replay {
namespace {

static_assert(std::endian::native == std::endian::little, "the journal's format is little-endian");

constexpr uint32_t kRecordMagic = 0x4C41574Au;    // "JWAL"
constexpr size_t kIoBufferBytes = 1 << 20;

struct RecordHeader {
  uint32_t magic;
  uint32_t type;
  uint32_t length;
  uint32_t crc;  // crc32c of type, length, payload
};
static_assert(sizeof(RecordHeader) == 16);

size_t record_bytes(size_t payload) { return (sizeof(RecordHeader) + payload + 7) & ~size_t(7); }

uint32_t record_crc(uint32_t type, uint32_t length, const void* payload) {
  const uint32_t fields[2] = {type, length};
  return crc32c(crc32c(0, fields, sizeof(fields)), payload, length);
}

// Sequential reads of a file of known size, through one buffer.
class FileReader {
 public:
  FileReader(int fd, const std::string& path) : fd_(fd), path_(path), buffer_(kIoBufferBytes) {}

  // Fills [data, data + n); the caller knows the bytes exist, so a short read means the
  // file shrank under us: throws.
  void read_exact(void* data, size_t n) {
    auto* out = static_cast<std::byte*>(data);
    while (n > 0) {
      if (pos_ == end_) {
        if (n >= buffer_.size()) {  // big payloads skip the buffer
          fill(out, n);
          offset_ += n;
          return;
        }
        const ssize_t r = pread_full(fd_, buffer_.data(), buffer_.size(), offset_);
        if (r < 0) throw file_error("reading", path_, errno);
        if (r == 0) throw std::runtime_error(path_ + ": file shrank while being read");
        pos_ = 0;
        end_ = size_t(r);
        offset_ += uint64_t(r);
      }
      const size_t take = std::min(n, end_ - pos_);
      std::memcpy(out, buffer_.data() + pos_, take);
      pos_ += take;
      out += take;
      n -= take;
    }
  }

 private:
  void fill(std::byte* out, size_t n) {
    const ssize_t r = pread_full(fd_, out, n, offset_);
    if (r < 0) throw file_error("reading", path_, errno);
    if (size_t(r) < n) throw std::runtime_error(path_ + ": file shrank while being read");
  }

  int fd_;
  const std::string& path_;
  std::vector<std::byte> buffer_;
  size_t pos_ = 0;
  size_t end_ = 0;
  uint64_t offset_ = 0;  // file offset of buffer_[end_]
};

struct BadRecord {
  uint64_t offset;
  const char* problem;
};

// Replays one segment up to its first bad record, if any, which it returns.
std::optional<BadRecord> replay_segment(const std::string& path,
                                        const std::function<void(uint32_t, std::span<const std::byte>)>& on_record,
                                        RecoveryStats& stats) {
  const int raw = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (raw < 0) throw file_error("opening segment", path, errno);
  FileDescriptor fd(raw);
  const uint64_t size = file_size(fd.get(), path);
  FileReader reader(fd.get(), path);
  std::vector<std::byte> payload;
  uint64_t offset = 0;
  ++stats.segments;
  while (offset < size) {
    const uint64_t left = size - offset;
    const char* problem = nullptr;
    RecordHeader h{};
    uint64_t bytes = 0;
    if (left < sizeof(h)) {
      problem = "torn record header";
    } else {
      reader.read_exact(&h, sizeof(h));
      if (h.magic != kRecordMagic) {
        problem = "bad record magic";
      } else if (h.length > Journal::kMaxRecordBytes) {
        problem = "record length over the limit";
      } else if ((bytes = record_bytes(h.length)) > left) {
        problem = "torn record";
      } else {
        payload.resize(bytes - sizeof(h));  // payload and padding
        reader.read_exact(payload.data(), payload.size());
        if (record_crc(h.type, h.length, payload.data()) != h.crc) problem = "record checksum mismatch";
      }
    }
    if (problem) return BadRecord{offset, problem};
    on_record(h.type, std::span<const std::byte>(payload.data(), h.length));
    offset += bytes;
    ++stats.records;
    stats.bytes += bytes;
  }
  return std::nullopt;
}

// Counts the valid records of `path` from `from` on, resynchronising after garbage by
// trying every 8-byte boundary (records are 8-aligned) for the magic and a matching
// checksum. Only on the corruption path, so it maps the file rather than streaming it.
// Returns the file's size.
uint64_t count_valid_records(const std::string& path, uint64_t from, const RecoveryOptions& options, JournalLoss& loss) {
  const int raw = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (raw < 0) throw file_error("opening segment", path, errno);
  FileDescriptor fd(raw);
  const uint64_t size = file_size(fd.get(), path);
  if (size <= from) return size;
  void* map = ::mmap(nullptr, size, PROT_READ, MAP_PRIVATE, fd.get(), 0);
  if (map == MAP_FAILED) throw file_error("mapping segment", path, errno);
  const std::unique_ptr<void, std::function<void(void*)>> unmap(map, [size](void* m) { ::munmap(m, size); });
  const auto* base = static_cast<const std::byte*>(map);
  for (uint64_t at = (from + 7) & ~uint64_t(7); at + sizeof(RecordHeader) <= size;) {
    RecordHeader h;
    std::memcpy(&h, base + at, sizeof(h));
    const bool valid = h.magic == kRecordMagic && h.length <= Journal::kMaxRecordBytes &&
                       record_bytes(h.length) <= size - at &&
                       record_crc(h.type, h.length, base + at + sizeof(h)) == h.crc;
    if (!valid) {
      at += 8;
      continue;
    }
    ++loss.records;
    if (options.transitions_in) {
      try {
        loss.transitions += options.transitions_in(h.type, std::span(base + at + sizeof(h), h.length));
      } catch (const std::exception&) {  // unreadable payload: its transitions are unknown
      }
    }
    at += record_bytes(h.length);
  }
  return size;
}

void truncate_segment(const std::string& path, uint64_t offset) {
  const int w = ::open(path.c_str(), O_WRONLY | O_CLOEXEC);
  if (w < 0) throw file_error("opening for truncation", path, errno);
  FileDescriptor writable(w);
  if (::ftruncate(w, off_t(offset)) != 0) throw file_error("truncating", path, errno);
  if (::fsync(w) != 0) throw file_error("fsync", path, errno);
}

// Under accept_loss: the bytes cut from `path` (from `offset`) go to a .lost file beside
// it, the later segments are renamed to .lost files, then `path` is truncated. Nothing
// acknowledged is deleted: someone may yet want to look at it.
void set_aside(const std::string& dir, const std::string& path, uint64_t offset, const std::vector<std::string>& later) {
  const std::string suffix = ".lost-" + std::to_string(uint64_t(::time(nullptr)));
  std::ifstream in(path, std::ios::binary);
  in.seekg(std::streamoff(offset));
  std::ofstream out(path + suffix, std::ios::binary | std::ios::trunc);
  out << in.rdbuf();  // at least the bad record's first byte: never an empty copy
  out.flush();
  if (!in || !out) throw std::runtime_error(path + suffix + ": cannot keep the cut bytes of the log: " + errno_text(errno));
  for (const std::string& p : later) std::filesystem::rename(p, p + suffix);
  truncate_segment(path, offset);
  if (!fsync_dir(dir.c_str())) throw file_error("fsync", dir, errno);
}

std::string corruption_text(const JournalLoss& l) {
  return fmt::format(
      "{}: corrupt journal: {} at byte offset {}; after it {} valid records holding {} transitions (in this segment "
      "and {} later ones, {} bytes), committed and so acknowledged to their actors, would be lost. Not a crash tail (that is a bad "
      "record at the end of the last segment with nothing valid after it), so the shard refuses to start. To go on "
      "without them: --accept-loss (polyak train --resume RUN_DIR --accept-loss) cuts the log there and keeps the cut "
      "bytes as .lost files",
      l.segment, l.problem, l.offset, l.records, l.transitions, l.later_segments, l.bytes);
}

}  // namespace

// ---------------------------------------------------------------------------------------
// Journal: the log.

Journal::Journal(const std::string& dir, bool sync, size_t buffer_bytes)
    : dir_(dir), sync_(sync), buffer_(std::max<size_t>(buffer_bytes, 64)), snapshots_(dir) {
  if (std::filesystem::create_directories(dir_) && sync_) {
    const std::string parent = std::filesystem::absolute(dir_).parent_path().string();
    if (!fsync_dir(parent.c_str())) throw file_error("fsync", parent, errno);
  }
  const DirectoryListing listing = list_shard_directory(dir_);
  uint64_t next = listing.segments.empty() ? 1 : listing.segments.back() + 1;
  if (const auto first = read_manifest(dir_)) next = std::max(next, *first);
  // Not below any snapshot on disk either: recovery without a MANIFEST may have loaded
  // snapshot N, and replays only segments from N on.
  if (!listing.snapshots.empty()) next = std::max(next, listing.snapshots.back());
  open_segment(next);
}

Journal::~Journal() {
  try {
    if (!failed_ && fd_ >= 0) commit();
  } catch (const std::exception& e) {
    spdlog::warn("journal {}: final commit failed: {}", dir_, e.what());
  }
  try {
    if (snapshots_.in_flight()) wait_snapshot();
  } catch (const std::exception& e) {
    spdlog::warn("journal {}: finishing the snapshot in flight failed: {}", dir_, e.what());
  }
  if (fd_ >= 0) ::close(fd_);
}

void Journal::check_usable() const {
  if (failed_ || fd_ < 0) {
    throw std::runtime_error("journal " + dir_ + ": an earlier write or sync failed; recover and reopen");
  }
}

void Journal::open_segment(uint64_t number) {
  const std::string p = path(segment_name(number));
  const int fd = ::open(p.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, 0644);
  if (fd < 0) {
    failed_ = true;
    throw file_error("creating segment", p, errno);
  }
  if (sync_ && !fsync_dir(dir_.c_str())) {
    const int err = errno;
    ::close(fd);
    failed_ = true;
    throw file_error("fsync", dir_, err);
  }
  fd_ = fd;
  segment_ = number;
  segment_records_ = 0;
}

void Journal::write_buffer() {
  if (used_ == 0) return;
  if (!write_all(fd_, buffer_.data(), used_)) {
    failed_ = true;
    throw file_error("writing", path(segment_name(segment_)), errno);
  }
  counters_.bytes_written += used_;
  used_ = 0;
  unsynced_ = true;
}

void Journal::append(uint32_t type, std::span<const std::byte> payload) {
  check_usable();
  if (payload.size() > kMaxRecordBytes) {
    throw std::invalid_argument("journal record of " + std::to_string(payload.size()) + " bytes exceeds the limit of " +
                                std::to_string(kMaxRecordBytes));
  }
  const size_t bytes = record_bytes(payload.size());
  if (buffer_.size() - used_ < bytes) {
    if (used_ > 0) {
      write_buffer();
      ++counters_.buffer_writes;
    }
    if (buffer_.size() < bytes) buffer_.resize(bytes);
  }
  const RecordHeader h{kRecordMagic, type, uint32_t(payload.size()),
                       record_crc(type, uint32_t(payload.size()), payload.data())};
  std::byte* out = buffer_.data() + used_;
  std::memcpy(out, &h, sizeof(h));
  if (!payload.empty()) std::memcpy(out + sizeof(h), payload.data(), payload.size());
  std::memset(out + sizeof(h) + payload.size(), 0, bytes - sizeof(h) - payload.size());
  used_ += bytes;
  ++segment_records_;
  ++counters_.records;
}

void Journal::commit() {
  check_usable();
  if (used_ == 0 && !unsynced_) return;
  const double start = now_seconds();
  write_buffer();
  if (sync_ && ::fdatasync(fd_) != 0) {
    // After a failed fdatasync the kernel may have dropped the dirty pages: what is on
    // disk is unknown, and a retry could wrongly succeed.
    failed_ = true;
    throw file_error("fdatasync", path(segment_name(segment_)), errno);
  }
  unsynced_ = false;
  const double seconds = now_seconds() - start;
  ++counters_.commits;
  counters_.commit_seconds += seconds;
  counters_.last_commit_seconds = seconds;
}

uint64_t Journal::rotate() {
  commit();
  if (::close(fd_) != 0) {
    fd_ = -1;
    failed_ = true;
    throw file_error("closing", path(segment_name(segment_)), errno);
  }
  fd_ = -1;
  open_segment(segment_ + 1);
  return segment_;
}

// ---------------------------------------------------------------------------------------
// Journal: snapshots.

pid_t Journal::start_snapshot(uint64_t first_segment_after, std::function<void(SnapshotSink&)> write_state) {
  if (snapshots_.in_flight()) throw std::logic_error("journal " + dir_ + ": a snapshot is already in flight");
  check_usable();
  if (first_segment_after != segment_ || segment_records_ != 0) {
    throw std::invalid_argument(
        "journal " + dir_ + ": a snapshot must start at the current segment (" + std::to_string(segment_) +
        ") before anything is appended to it; asked for segment " + std::to_string(first_segment_after) + " with " +
        std::to_string(segment_records_) + " records in the current one: rotate() first");
  }
  const pid_t pid = snapshots_.start(first_segment_after, write_state);
  counters_.last_fork_seconds = snapshots_.last_fork_seconds();
  return pid;
}

bool Journal::poll_snapshot() {
  SnapshotWriter::Outcome outcome;
  return snapshots_.poll(outcome) && finish_snapshot(outcome);
}

bool Journal::wait_snapshot() {
  SnapshotWriter::Outcome outcome;
  return snapshots_.wait(outcome) && finish_snapshot(outcome);
}

bool Journal::finish_snapshot(const SnapshotWriter::Outcome& outcome) {
  if (!outcome.ok) {
    ++counters_.snapshots_failed;
    last_snapshot_error_ = outcome.error;
    spdlog::warn("journal {}: snapshot {} failed ({}); MANIFEST unchanged", dir_, snapshots_.path(), outcome.error);
    return false;
  }
  const uint64_t n = outcome.segment;
  write_manifest(dir_, n, /*sync=*/true);
  const DirectoryListing listing = list_shard_directory(dir_);
  for (uint64_t s : listing.snapshots) {
    if (s < n) remove_obsolete(path(snapshot_name(s)));
  }
  for (uint64_t s : listing.segments) {
    if (s < n) remove_obsolete(path(segment_name(s)));
  }
  struct stat st {};
  if (::stat(snapshots_.path().c_str(), &st) == 0) counters_.last_snapshot_bytes = uint64_t(st.st_size);
  ++counters_.snapshots_completed;
  return true;
}

void Journal::snapshot_now(uint64_t first_segment_after, std::function<void(SnapshotSink&)> write_state) {
  if (snapshots_.in_flight()) wait_snapshot();
  start_snapshot(first_segment_after, std::move(write_state));
  if (!wait_snapshot()) {
    throw std::runtime_error("journal " + dir_ + ": snapshot failed: " + last_snapshot_error_);
  }
}

// ---------------------------------------------------------------------------------------
// Recovery.

JournalCorruption::JournalCorruption(JournalLoss loss)
    : std::runtime_error(corruption_text(loss)), loss_(std::move(loss)) {}

namespace {

// No MANIFEST, but snapshot files: which N to recover from (0: the log alone), keeping
// every file (journal.h says why this never loses acknowledged data silently).
uint64_t choose_unmarked_snapshot(const std::string& dir, const DirectoryListing& listing,
                                  const RecoveryOptions& options, RecoveryStats& stats) {
  for (uint64_t s : listing.snapshots) stats.unmarked_snapshots.push_back(snapshot_name(s));
  const std::string names = fmt::format("{}", fmt::join(stats.unmarked_snapshots, ", "));
  if (!listing.segments.empty() && listing.segments.front() == 1) {
    stats.unmarked_choice = "the log still starts at segment 1 and holds the whole state: replaying it alone";
    return 0;
  }
  std::string why;
  for (auto it = listing.snapshots.rbegin(); it != listing.snapshots.rend(); ++it) {
    try {
      check_snapshot(dir + "/" + snapshot_name(*it));
      stats.unmarked_choice = "loading " + snapshot_name(*it) + ", the newest whose checksum holds, and the log after it";
      return *it;
    } catch (const std::runtime_error& e) {
      why += std::string("; ") + e.what();
    }
  }
  if (!options.accept_loss) {
    throw std::runtime_error(dir + ": no MANIFEST, and none of the snapshots " + names + " is intact" + why +
                             "; they are kept. Restore the MANIFEST, or go on without them with --accept-loss");
  }
  stats.unmarked_choice = "none is intact" + why + "; --accept-loss: replaying the log alone";
  return 0;
}

// The log from segment `first` on: every segment in order, up to the first bad record;
// then a torn tail is cut, or corruption refused or (accept_loss) cut and reported.
void replay_log(const std::string& dir, const std::vector<uint64_t>& segments, uint64_t first,
                const std::function<void(uint32_t, std::span<const std::byte>)>& on_record,
                const RecoveryOptions& options, RecoveryStats& stats) {
  for (size_t i = 0; i < segments.size(); ++i) {
    const uint64_t expected = i > 0 ? segments[i - 1] + 1 : first;
    if (segments[i] != expected) {
      throw std::runtime_error(dir + "/" + segment_name(expected) + ": log segment missing (next present: " +
                               segment_name(segments[i]) + ")");
    }
    const std::string path = dir + "/" + segment_name(segments[i]);
    const std::optional<BadRecord> bad = replay_segment(path, on_record, stats);
    if (!bad) continue;
    JournalLoss loss{path, bad->offset, bad->problem};
    loss.bytes = count_valid_records(path, bad->offset + 8, options, loss) - bad->offset;
    std::vector<std::string> later;
    for (size_t j = i + 1; j < segments.size(); ++j) {
      later.push_back(dir + "/" + segment_name(segments[j]));
      loss.bytes += count_valid_records(later.back(), 0, options, loss);
    }
    loss.later_segments = later.size();
    if (later.empty() && loss.records == 0) {
      spdlog::warn("journal: {} at offset {} of {}, the last segment, with no valid record after it: a crash tail; "
                   "truncating {} bytes", bad->problem, bad->offset, path, loss.bytes);
      truncate_segment(path, bad->offset);
      stats.truncated_bytes = loss.bytes;
      stats.truncated_segment = path;
      return;
    }
    if (!options.accept_loss) throw JournalCorruption(loss);
    set_aside(dir, path, bad->offset, later);
    stats.truncated_bytes = loss.bytes;
    stats.truncated_segment = path;
    stats.loss = loss;
    return;
  }
}

}  // namespace

RecoveryStats Journal::recover(const std::string& dir, std::function<void(SnapshotSource&)> read_state,
                               std::function<void(uint32_t type, std::span<const std::byte>)> on_record,
                               const RecoveryOptions& options) {
  RecoveryStats stats;
  if (!std::filesystem::exists(dir)) return stats;
  const DirectoryListing listing = list_shard_directory(dir);
  for (const std::string& name : listing.tmp_files) {
    if (remove_obsolete(dir + "/" + name)) ++stats.files_removed;
  }

  const std::optional<uint64_t> manifest = read_manifest(dir);
  uint64_t first = manifest.value_or(0);
  if (!manifest && !listing.snapshots.empty()) first = choose_unmarked_snapshot(dir, listing, options, stats);
  if (first > 0) {
    stats.snapshot_bytes = load_snapshot(dir + "/" + snapshot_name(first), read_state);
    stats.snapshot_loaded = true;
    stats.snapshot_segment = first;
  }
  std::vector<uint64_t> segments;
  for (uint64_t s : listing.segments) {
    if (s >= first) {
      segments.push_back(s);
    } else if (manifest && remove_obsolete(dir + "/" + segment_name(s))) {  // the snapshot holds them
      ++stats.files_removed;
    }
  }
  if (manifest) {
    // Snapshots the MANIFEST does not name: older ones, or ones whose writer died before
    // the marker (the named snapshot and the log hold everything they do).
    for (uint64_t s : listing.snapshots) {
      if (s != first && remove_obsolete(dir + "/" + snapshot_name(s))) ++stats.files_removed;
    }
  } else if (first == 0 && !segments.empty() && segments.front() != 1 && !options.accept_loss) {
    throw std::runtime_error(dir + ": the log starts at " + segment_name(segments.front()) +
                             ", but there is no MANIFEST and no snapshot to hold the segments before it: their records "
                             "are lost. Restore the MANIFEST and the snapshot, or go on without them with --accept-loss");
  }
  replay_log(dir, segments, first > 0 ? first : (segments.empty() ? 0 : segments.front()), on_record, options, stats);
  return stats;
}

}  // namespace polyak::replay
