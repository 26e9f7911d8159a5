#include "replay/durability.h"

#include <fcntl.h>
#include <sys/prctl.h>
#include <csignal>
#include <sys/resource.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <spdlog/spdlog.h>

#include <algorithm>
#include <array>
#include <bit>
#include <cerrno>
#include <cinttypes>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <optional>
#include <stdexcept>
#include <string_view>

#include "common/clock.h"
#include "common/crc32c.h"

namespace polyak::replay {
namespace {

static_assert(std::endian::native == std::endian::little, "the journal's format is little-endian");

constexpr uint32_t kRecordMagic = 0x4C41574Au;    // "JWAL"
constexpr uint32_t kSnapshotMagic = 0x50414E53u;  // "SNAP"
constexpr size_t kIoBufferBytes = 1 << 20;
constexpr size_t kMaxManifestBytes = 4096;
constexpr const char* kManifestName = "MANIFEST";
constexpr const char* kManifestTmpName = "MANIFEST.tmp";
constexpr std::string_view kManifestFirstLine = "polyak-replay-journal 1\n";

struct RecordHeader {
  uint32_t magic;
  uint32_t type;
  uint32_t length;
  uint32_t crc;  // crc32c of type, length, payload
};
static_assert(sizeof(RecordHeader) == 16);

struct SnapshotTrailer {
  uint32_t magic;
  uint32_t crc;     // crc32c of the state bytes
  uint64_t length;  // state bytes before the trailer
};
static_assert(sizeof(SnapshotTrailer) == 16);

size_t record_bytes(size_t payload) { return (sizeof(RecordHeader) + payload + 7) & ~size_t(7); }

uint32_t record_crc(uint32_t type, uint32_t length, const void* payload) {
  const uint32_t fields[2] = {type, length};
  return crc32c(crc32c(0, fields, sizeof(fields)), payload, length);
}

std::string numbered(const char* prefix, uint64_t n, const char* suffix) {
  char name[64];
  std::snprintf(name, sizeof(name), "%s%016" PRIu64 "%s", prefix, n, suffix);
  return name;
}
std::string segment_name(uint64_t n) { return numbered("log-", n, ".bin"); }
std::string snapshot_name(uint64_t n) { return numbered("snapshot-", n, ".bin"); }

// "log-0000000000000007.bin" -> 7 for prefix "log-", suffix ".bin"; exactly 16 digits.
std::optional<uint64_t> parse_numbered(std::string_view name, std::string_view prefix, std::string_view suffix) {
  if (name.size() != prefix.size() + 16 + suffix.size() || !name.starts_with(prefix) || !name.ends_with(suffix)) {
    return std::nullopt;
  }
  uint64_t n = 0;
  for (char c : name.substr(prefix.size(), 16)) {
    if (c < '0' || c > '9') return std::nullopt;
    n = n * 10 + uint64_t(c - '0');
  }
  return n;
}

std::runtime_error errno_error(std::string_view what, const std::string& path, int err) {
  return std::runtime_error(std::string(what) + " " + path + ": " + std::strerror(err));
}

// Untranslated, lock-free errno text: usable in the forked child, where strerror's
// locale lookup might wait on a lock another thread held at the fork.
const char* errno_text(int err) {
  const char* text = strerrordesc_np(err);
  return text ? text : "unknown error";
}

// Writes all of [data, data + n), retrying short writes and EINTR. False with errno set.
bool write_all(int fd, const void* data, size_t n) {
  const auto* p = static_cast<const char*>(data);
  while (n > 0) {
    const ssize_t w = ::write(fd, p, n);
    if (w < 0) {
      if (errno == EINTR) continue;
      return false;
    }
    p += w;
    n -= size_t(w);
  }
  return true;
}

// Reads up to n bytes at `offset`; fewer only at end of file. -1 with errno set.
ssize_t pread_full(int fd, void* data, size_t n, uint64_t offset) {
  auto* p = static_cast<char*>(data);
  size_t done = 0;
  while (done < n) {
    const ssize_t r = ::pread(fd, p + done, n - done, off_t(offset + done));
    if (r < 0) {
      if (errno == EINTR) continue;
      return -1;
    }
    if (r == 0) break;
    done += size_t(r);
  }
  return ssize_t(done);
}

// Makes renames and creations in `dir` durable. False with errno set. Child-safe.
bool fsync_dir(const char* dir) {
  const int fd = ::open(dir, O_RDONLY | O_DIRECTORY | O_CLOEXEC);
  if (fd < 0) return false;
  const bool ok = ::fsync(fd) == 0;
  const int err = errno;
  ::close(fd);
  errno = err;
  return ok;
}

class Fd {
 public:
  explicit Fd(int fd) : fd_(fd) {}
  ~Fd() {
    if (fd_ >= 0) ::close(fd_);
  }
  Fd(const Fd&) = delete;
  Fd& operator=(const Fd&) = delete;
  int get() const { return fd_; }

 private:
  int fd_;
};

uint64_t file_size(int fd, const std::string& path) {
  struct stat st {};
  if (::fstat(fd, &st) != 0) throw errno_error("fstat", path, errno);
  return uint64_t(st.st_size);
}

struct Listing {
  std::vector<uint64_t> segments;   // sorted
  std::vector<uint64_t> snapshots;  // sorted
  std::vector<std::string> tmp_files;
};

Listing list_dir(const std::string& dir) {
  Listing listing;
  for (const auto& entry : std::filesystem::directory_iterator(dir)) {
    const std::string name = entry.path().filename().string();
    if (auto n = parse_numbered(name, "log-", ".bin")) {
      listing.segments.push_back(*n);
    } else if (auto m = parse_numbered(name, "snapshot-", ".bin")) {
      listing.snapshots.push_back(*m);
    } else if (name == kManifestTmpName || parse_numbered(name, "snapshot-", ".bin.tmp")) {
      listing.tmp_files.push_back(name);
    }
  }
  std::sort(listing.segments.begin(), listing.segments.end());
  std::sort(listing.snapshots.begin(), listing.snapshots.end());
  return listing;
}

// Deletes an obsolete file; a failure only costs disk space, so it is logged, not thrown.
bool remove_obsolete(const std::string& path) {
  if (::unlink(path.c_str()) == 0) return true;
  if (errno != ENOENT) spdlog::warn("journal: cannot delete obsolete {}: {}", path, std::strerror(errno));
  return false;
}

// MANIFEST, text:
//   polyak-replay-journal 1
//   snapshot snapshot-<N>.bin
//   first_segment <N>
//   crc32c <8 hex digits of the crc32c of the lines above>
std::string manifest_text(uint64_t first_segment) {
  std::string body(kManifestFirstLine);
  body += "snapshot " + snapshot_name(first_segment) + "\n";
  body += "first_segment " + std::to_string(first_segment) + "\n";
  char crc_line[32];
  std::snprintf(crc_line, sizeof(crc_line), "crc32c %08x\n", crc32c(0, body.data(), body.size()));
  return body + crc_line;
}

// The manifest's N, or nullopt when there is no MANIFEST. Throws naming it when malformed.
std::optional<uint64_t> read_manifest(const std::string& dir) {
  const std::string path = dir + "/" + kManifestName;
  const int raw = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (raw < 0) {
    if (errno == ENOENT) return std::nullopt;
    throw errno_error("opening", path, errno);
  }
  Fd fd(raw);
  std::string text(kMaxManifestBytes + 1, '\0');
  const ssize_t n = pread_full(fd.get(), text.data(), text.size(), 0);
  if (n < 0) throw errno_error("reading", path, errno);
  text.resize(size_t(n));
  const auto bad = [&](const char* why) { return std::runtime_error(path + ": malformed manifest (" + why + ")"); };
  if (text.size() > kMaxManifestBytes) throw bad("too long");
  if (!text.starts_with(kManifestFirstLine)) throw bad("unknown header line");
  const size_t crc_at = text.rfind("crc32c ");
  if (crc_at == std::string::npos) throw bad("no crc32c line");
  unsigned stored = 0;
  char end = 0;
  if (std::sscanf(text.c_str() + crc_at, "crc32c %8x%c", &stored, &end) != 2 || end != '\n' ||
      crc_at + 16 != text.size()) {
    throw bad("bad crc32c line");
  }
  if (stored != crc32c(0, text.data(), crc_at)) throw bad("checksum mismatch");
  unsigned long long first = 0;
  char snapshot[64] = {};
  if (std::sscanf(text.c_str() + kManifestFirstLine.size(), "snapshot %63s first_segment %llu", snapshot, &first) !=
      2) {
    throw bad("missing snapshot or first_segment");
  }
  if (text != manifest_text(first)) throw bad("snapshot name does not match first_segment");
  return uint64_t(first);
}

// tmp, write, fsync, rename, directory fsync. Throws naming the file.
void write_manifest(const std::string& dir, uint64_t first_segment, bool sync) {
  const std::string tmp = dir + "/" + kManifestTmpName;
  const std::string path = dir + "/" + kManifestName;
  const std::string text = manifest_text(first_segment);
  const int raw = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  if (raw < 0) throw errno_error("creating", tmp, errno);
  {
    Fd fd(raw);
    if (!write_all(fd.get(), text.data(), text.size())) throw errno_error("writing", tmp, errno);
    if (sync && ::fsync(fd.get()) != 0) throw errno_error("fsync", tmp, errno);
  }
  if (::rename(tmp.c_str(), path.c_str()) != 0) throw errno_error("renaming to", path, errno);
  if (sync && !fsync_dir(dir.c_str())) throw errno_error("fsync", dir, errno);
}

// Closes every descriptor but 0-2, a and b: the forked child then holds no copy of the
// parent's sockets (a peer would not see the parent close a connection while the child
// lived; an epoll set would keep reporting a descriptor the parent closed).
void close_inherited(int a, int b) {
  std::array<unsigned, 5> kept = {0, 1, 2, unsigned(a), unsigned(b)};  // no allocation
  std::sort(kept.begin(), kept.end());
  const auto close_between = [](unsigned from, unsigned to) {  // inclusive
    if (from > to) return;
    if (::close_range(from, to, 0) == 0) return;
    // Kernels before 5.9 have no close_range.
    rlimit limit{};
    const unsigned top =
        ::getrlimit(RLIMIT_NOFILE, &limit) == 0 ? unsigned(std::min<rlim_t>(limit.rlim_cur, 1 << 20)) : 1024u;
    for (unsigned fd = from; fd <= to && fd < top; ++fd) ::close(int(fd));
  };
  unsigned next = 0;
  for (unsigned fd : kept) {
    if (fd > next) close_between(next, fd - 1);
    next = std::max(next, fd + 1);
  }
  close_between(next, ~0u);
}

// Child-side failure: one line to the parent through the pipe, then exit 1.
[[noreturn]] void child_fail(int error_pipe, const char* tmp_path, const char* message) {
  if (tmp_path) ::unlink(tmp_path);
  (void)!::write(error_pipe, message, std::strlen(message));
  ::_exit(1);
}

[[noreturn]] void child_fail_errno(int error_pipe, const char* tmp_path, const char* what, const char* path) {
  const int err = errno;
  char message[1024];
  std::snprintf(message, sizeof(message), "%s %s: %s", what, path, errno_text(err));
  child_fail(error_pipe, tmp_path, message);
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
        if (r < 0) throw errno_error("reading", path_, errno);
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
    if (r < 0) throw errno_error("reading", path_, errno);
    if (size_t(r) < n) throw std::runtime_error(path_ + ": file shrank while being read");
  }

  int fd_;
  const std::string& path_;
  std::vector<std::byte> buffer_;
  size_t pos_ = 0;
  size_t end_ = 0;
  uint64_t offset_ = 0;  // file offset of buffer_[end_]
};

// Replays one segment. In the last segment a bad record ends the log (truncated);
// elsewhere it throws.
void replay_segment(const std::string& path, bool last,
                    const std::function<void(uint32_t, std::span<const std::byte>)>& on_record,
                    RecoveryStats& stats) {
  const int raw = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (raw < 0) throw errno_error("opening segment", path, errno);
  Fd fd(raw);
  const uint64_t size = file_size(fd.get(), path);
  FileReader reader(fd.get(), path);
  std::vector<std::byte> payload;
  uint64_t offset = 0;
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
    if (problem) {
      if (!last) throw std::runtime_error(path + ": " + problem + " at offset " + std::to_string(offset));
      spdlog::warn("journal: {} at offset {} of {}, the last segment: a crash tail; truncating {} bytes", problem,
                   offset, path, left);
      const int w = ::open(path.c_str(), O_WRONLY | O_CLOEXEC);
      if (w < 0) throw errno_error("opening for truncation", path, errno);
      Fd writable(w);
      if (::ftruncate(w, off_t(offset)) != 0) throw errno_error("truncating", path, errno);
      if (::fsync(w) != 0) throw errno_error("fsync", path, errno);
      stats.truncated_bytes = left;
      stats.truncated_segment = path;
      break;
    }
    on_record(h.type, std::span<const std::byte>(payload.data(), h.length));
    offset += bytes;
    ++stats.records;
    stats.bytes += bytes;
  }
  ++stats.segments;
}

}  // namespace

// ---------------------------------------------------------------------------------------
// SnapshotSink (runs in the child) and SnapshotSource.

void SnapshotSink::write(std::span<const std::byte> bytes) {
  crc_ = crc32c(crc_, bytes.data(), bytes.size());
  bytes_ += bytes.size();
  if (used_ + bytes.size() > buffer_.size()) {
    flush();
    if (bytes.size() >= buffer_.size()) {  // big regions go straight to the file
      if (!write_all(fd_, bytes.data(), bytes.size())) {
        throw std::runtime_error(std::string("snapshot write: ") + errno_text(errno));
      }
      return;
    }
  }
  if (!bytes.empty()) std::memcpy(buffer_.data() + used_, bytes.data(), bytes.size());
  used_ += bytes.size();
}

void SnapshotSink::flush() {
  if (used_ > 0 && !write_all(fd_, buffer_.data(), used_)) {
    throw std::runtime_error(std::string("snapshot write: ") + errno_text(errno));
  }
  used_ = 0;
}

SnapshotSource::SnapshotSource(int fd, std::string path, uint64_t length)
    : fd_(fd), path_(std::move(path)), remaining_(length), buffer_(kIoBufferBytes) {}

void SnapshotSource::read(std::span<std::byte> out) {
  if (out.size() > remaining_) {
    throw std::runtime_error(path_ + ": read_state wants " + std::to_string(out.size()) + " bytes, only " +
                             std::to_string(remaining_) + " remain in the snapshot");
  }
  while (!out.empty()) {
    if (pos_ == end_) {
      // The buffer is empty, so every remaining byte is still in the file. The file offset
      // only moves here (load_snapshot verified with pread), so it starts at 0.
      const size_t want = size_t(std::min<uint64_t>(buffer_.size(), remaining_));
      ssize_t r;
      do {
        r = ::read(fd_, buffer_.data(), want);
      } while (r < 0 && errno == EINTR);
      if (r < 0) throw errno_error("reading snapshot", path_, errno);
      if (r == 0) throw std::runtime_error(path_ + ": snapshot shrank while being read");
      pos_ = 0;
      end_ = size_t(r);
    }
    const size_t take = std::min(out.size(), end_ - pos_);
    std::memcpy(out.data(), buffer_.data() + pos_, take);
    pos_ += take;
    remaining_ -= take;
    out = out.subspan(take);
  }
}

// ---------------------------------------------------------------------------------------
// Journal: the log.

Journal::Journal(const std::string& dir, bool sync, size_t buffer_bytes)
    : dir_(dir), sync_(sync), buffer_(std::max<size_t>(buffer_bytes, 64)) {
  if (std::filesystem::create_directories(dir_) && sync_) {
    const std::string parent = std::filesystem::absolute(dir_).parent_path().string();
    if (!fsync_dir(parent.c_str())) throw errno_error("fsync", parent, errno);
  }
  const Listing listing = list_dir(dir_);
  uint64_t next = listing.segments.empty() ? 1 : listing.segments.back() + 1;
  if (const auto first = read_manifest(dir_)) next = std::max(next, *first);
  open_segment(next);
}

Journal::~Journal() {
  try {
    if (!failed_ && fd_ >= 0) commit();
  } catch (const std::exception& e) {
    spdlog::warn("journal {}: final commit failed: {}", dir_, e.what());
  }
  try {
    if (child_ > 0) wait_snapshot();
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
    throw errno_error("creating segment", p, errno);
  }
  if (sync_ && !fsync_dir(dir_.c_str())) {
    const int err = errno;
    ::close(fd);
    failed_ = true;
    throw errno_error("fsync", dir_, err);
  }
  fd_ = fd;
  segment_ = number;
  segment_records_ = 0;
}

void Journal::write_buffer() {
  if (used_ == 0) return;
  if (!write_all(fd_, buffer_.data(), used_)) {
    failed_ = true;
    throw errno_error("writing", path(segment_name(segment_)), errno);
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
    throw errno_error("fdatasync", path(segment_name(segment_)), errno);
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
    throw errno_error("closing", path(segment_name(segment_)), errno);
  }
  fd_ = -1;
  open_segment(segment_ + 1);
  return segment_;
}

// ---------------------------------------------------------------------------------------
// Journal: snapshots.

pid_t Journal::start_snapshot(uint64_t first_segment_after, std::function<void(SnapshotSink&)> write_state) {
  if (child_ > 0) throw std::logic_error("journal " + dir_ + ": a snapshot is already in flight");
  check_usable();
  if (first_segment_after != segment_ || segment_records_ != 0) {
    throw std::invalid_argument(
        "journal " + dir_ + ": a snapshot must start at the current segment (" + std::to_string(segment_) +
        ") before anything is appended to it; asked for segment " + std::to_string(first_segment_after) + " with " +
        std::to_string(segment_records_) + " records in the current one: rotate() first");
  }
  if (snapshot_buffer_.empty()) snapshot_buffer_.resize(kIoBufferBytes);
  child_path_ = path(snapshot_name(first_segment_after));
  child_tmp_path_ = child_path_ + ".tmp";
  int pipe_fds[2];
  if (::pipe2(pipe_fds, O_CLOEXEC | O_NONBLOCK) != 0) throw errno_error("pipe for snapshot", child_path_, errno);
  const double start = now_seconds();
  parent_pid_ = ::getpid();
  const pid_t pid = ::fork();
  if (pid == 0) run_snapshot_child(pipe_fds[1], write_state);  // never returns
  const int fork_errno = errno;
  counters_.last_fork_seconds = now_seconds() - start;
  ::close(pipe_fds[1]);
  if (pid < 0) {
    ::close(pipe_fds[0]);
    throw errno_error("fork for snapshot", child_path_, fork_errno);
  }
  child_ = pid;
  child_errors_ = pipe_fds[0];
  child_segment_ = first_segment_after;
  return pid;
}

// In the child: only this thread exists. No spdlog, no ZeroMQ, no locks; exits, never
// returns or throws into the caller's stack.
void Journal::run_snapshot_child(int error_pipe, const std::function<void(SnapshotSink&)>& write_state) {
  // Die with the shard: an orphaned writer would race the restarted shard's recovery
  // (which owns the directory then). If the shard died before this line, exit at once.
  ::prctl(PR_SET_PDEATHSIG, SIGKILL);
  if (::getppid() != parent_pid_) ::_exit(1);
  const char* tmp = child_tmp_path_.c_str();
  const int fd = ::open(tmp, O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  if (fd < 0) child_fail_errno(error_pipe, nullptr, "creating", tmp);
  close_inherited(fd, error_pipe);
  try {
    SnapshotSink sink(fd, snapshot_buffer_);
    write_state(sink);
    sink.flush();
    const SnapshotTrailer trailer{kSnapshotMagic, sink.crc_, sink.bytes_};
    if (!write_all(fd, &trailer, sizeof(trailer))) child_fail_errno(error_pipe, tmp, "writing", tmp);
  } catch (const std::exception& e) {
    char message[1024];
    std::snprintf(message, sizeof(message), "writing %s: %s", tmp, e.what());
    child_fail(error_pipe, tmp, message);
  } catch (...) {
    char message[1024];
    std::snprintf(message, sizeof(message), "writing %s: write_state threw a non-exception", tmp);
    child_fail(error_pipe, tmp, message);
  }
  if (::fsync(fd) != 0) child_fail_errno(error_pipe, tmp, "fsync", tmp);
  if (::close(fd) != 0) child_fail_errno(error_pipe, tmp, "closing", tmp);
  if (::rename(tmp, child_path_.c_str()) != 0) child_fail_errno(error_pipe, tmp, "renaming", tmp);
  if (!fsync_dir(dir_.c_str())) child_fail_errno(error_pipe, nullptr, "fsync", dir_.c_str());
  ::_exit(0);
}

bool Journal::poll_snapshot() {
  if (child_ <= 0) return false;
  int status = 0;
  const pid_t r = ::waitpid(child_, &status, WNOHANG);
  if (r == 0 || (r < 0 && errno == EINTR)) return false;
  return finish_snapshot(status, r < 0 ? errno : 0);
}

bool Journal::wait_snapshot() {
  if (child_ <= 0) return false;
  int status = 0;
  pid_t r;
  do {
    r = ::waitpid(child_, &status, 0);
  } while (r < 0 && errno == EINTR);
  return finish_snapshot(status, r < 0 ? errno : 0);
}

bool Journal::finish_snapshot(int status, int wait_error) {
  const uint64_t n = child_segment_;
  char message[1024];
  ssize_t got = ::read(child_errors_, message, sizeof(message) - 1);
  message[std::max<ssize_t>(got, 0)] = '\0';
  ::close(child_errors_);
  child_errors_ = -1;
  child_ = -1;

  const bool ok = wait_error == 0 && WIFEXITED(status) && WEXITSTATUS(status) == 0;
  if (!ok) {
    std::string why;
    if (wait_error != 0) {
      why = std::string("waitpid: ") + std::strerror(wait_error);  // e.g. SIGCHLD ignored: ECHILD
    } else if (WIFSIGNALED(status)) {
      why = "killed by signal " + std::to_string(WTERMSIG(status));
    } else {
      why = "exit status " + std::to_string(WEXITSTATUS(status));
    }
    if (message[0] != '\0') why += ": " + std::string(message);
    ::unlink(child_tmp_path_.c_str());
    ++counters_.snapshots_failed;
    last_snapshot_error_ = why;
    spdlog::warn("journal {}: snapshot {} failed ({}); MANIFEST unchanged", dir_, child_path_, why);
    return false;
  }

  write_manifest(dir_, n, /*sync=*/true);
  const Listing listing = list_dir(dir_);
  for (uint64_t s : listing.snapshots) {
    if (s < n) remove_obsolete(path(snapshot_name(s)));
  }
  for (uint64_t s : listing.segments) {
    if (s < n) remove_obsolete(path(segment_name(s)));
  }
  struct stat st {};
  if (::stat(child_path_.c_str(), &st) == 0) counters_.last_snapshot_bytes = uint64_t(st.st_size);
  ++counters_.snapshots_completed;
  return true;
}

void Journal::snapshot_now(uint64_t first_segment_after, std::function<void(SnapshotSink&)> write_state) {
  if (child_ > 0) wait_snapshot();
  start_snapshot(first_segment_after, std::move(write_state));
  if (!wait_snapshot()) {
    throw std::runtime_error("journal " + dir_ + ": snapshot failed: " + last_snapshot_error_);
  }
}

// ---------------------------------------------------------------------------------------
// Recovery.

// Checks the trailer and the checksum, then gives the state to read_state.
void Journal::load_snapshot(const std::string& path, const std::function<void(SnapshotSource&)>& read_state,
                            RecoveryStats& stats, uint64_t first_segment) {
  const int raw = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (raw < 0) throw errno_error("opening snapshot", path, errno);
  Fd fd(raw);
  const uint64_t size = file_size(fd.get(), path);
  if (size < sizeof(SnapshotTrailer)) throw std::runtime_error(path + ": snapshot too short for its trailer");
  SnapshotTrailer trailer{};
  if (pread_full(fd.get(), &trailer, sizeof(trailer), size - sizeof(trailer)) != ssize_t(sizeof(trailer))) {
    throw errno_error("reading snapshot trailer", path, errno);
  }
  if (trailer.magic != kSnapshotMagic) throw std::runtime_error(path + ": bad snapshot trailer magic");
  if (trailer.length != size - sizeof(trailer)) {
    throw std::runtime_error(path + ": snapshot trailer says " + std::to_string(trailer.length) + " bytes, file holds " +
                             std::to_string(size - sizeof(trailer)));
  }
  {
    std::vector<std::byte> buffer(kIoBufferBytes);
    uint32_t crc = 0;
    for (uint64_t offset = 0; offset < trailer.length;) {
      const size_t want = size_t(std::min<uint64_t>(buffer.size(), trailer.length - offset));
      if (pread_full(fd.get(), buffer.data(), want, offset) != ssize_t(want)) {
        throw errno_error("reading snapshot", path, errno);
      }
      crc = crc32c(crc, buffer.data(), want);
      offset += want;
    }
    if (crc != trailer.crc) throw std::runtime_error(path + ": snapshot checksum mismatch");
  }
  SnapshotSource source(fd.get(), path, trailer.length);
  read_state(source);
  if (source.remaining() != 0) {
    throw std::runtime_error(path + ": read_state left " + std::to_string(source.remaining()) + " of " +
                             std::to_string(trailer.length) + " snapshot bytes unread");
  }
  stats.snapshot_loaded = true;
  stats.snapshot_segment = first_segment;
  stats.snapshot_bytes = trailer.length;
}

RecoveryStats Journal::recover(const std::string& dir, std::function<void(SnapshotSource&)> read_state,
                               std::function<void(uint32_t type, std::span<const std::byte>)> on_record) {
  RecoveryStats stats;
  if (!std::filesystem::exists(dir)) return stats;
  const Listing listing = list_dir(dir);
  for (const std::string& name : listing.tmp_files) {
    if (remove_obsolete(dir + "/" + name)) ++stats.files_removed;
  }

  const std::optional<uint64_t> manifest = read_manifest(dir);
  const uint64_t first = manifest.value_or(0);
  if (manifest) load_snapshot(dir + "/" + snapshot_name(first), read_state, stats, first);
  // Snapshots the MANIFEST does not name: older ones, or ones whose writer died before
  // the marker. Segments below N: the snapshot holds them.
  for (uint64_t s : listing.snapshots) {
    if ((!manifest || s != first) && remove_obsolete(dir + "/" + snapshot_name(s))) ++stats.files_removed;
  }
  std::vector<uint64_t> segments;
  for (uint64_t s : listing.segments) {
    if (s >= first) {
      segments.push_back(s);
    } else if (remove_obsolete(dir + "/" + segment_name(s))) {
      ++stats.files_removed;
    }
  }

  for (size_t i = 0; i < segments.size(); ++i) {
    const uint64_t expected = i > 0 ? segments[i - 1] + 1 : (manifest ? first : segments[0]);
    if (segments[i] != expected) {
      throw std::runtime_error(dir + "/" + segment_name(expected) + ": log segment missing (next present: " +
                               segment_name(segments[i]) + ")");
    }
    replay_segment(dir + "/" + segment_name(segments[i]), i + 1 == segments.size(), on_record, stats);
  }
  return stats;
}

}  // namespace polyak::replay
