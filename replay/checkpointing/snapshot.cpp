#include "replay/checkpointing/snapshot.h"

#include <fcntl.h>
#include <sys/prctl.h>
#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <array>
#include <bit>
#include <cerrno>
#include <csignal>
#include <cstdio>
#include <cstring>
#include <stdexcept>

#include "common/atomic_file.h"
#include "common/clock.h"
#include "common/crc32c.h"
#include "replay/checkpointing/shard_directory.h"

namespace polyak::replay {
namespace {

static_assert(std::endian::native == std::endian::little, "the snapshot's format is little-endian");

constexpr uint32_t kSnapshotMagic = 0x50414E53u;  // "SNAP"
constexpr size_t kIoBufferBytes = 1 << 20;

struct SnapshotTrailer {
  uint32_t magic;
  uint32_t crc;     // crc32c of the state bytes
  uint64_t length;  // state bytes before the trailer
};
static_assert(sizeof(SnapshotTrailer) == 16);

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

// The trailer of the open snapshot `fd`, checked against the file's size.
SnapshotTrailer read_trailer(int fd, const std::string& path) {
  const uint64_t size = file_size(fd, path);
  if (size < sizeof(SnapshotTrailer)) throw std::runtime_error(path + ": snapshot too short for its trailer");
  SnapshotTrailer trailer{};
  if (pread_full(fd, &trailer, sizeof(trailer), size - sizeof(trailer)) != ssize_t(sizeof(trailer))) {
    throw file_error("reading snapshot trailer", path, errno);
  }
  if (trailer.magic != kSnapshotMagic) throw std::runtime_error(path + ": bad snapshot trailer magic");
  if (trailer.length != size - sizeof(trailer)) {
    throw std::runtime_error(path + ": snapshot trailer says " + std::to_string(trailer.length) + " bytes, file holds " +
                             std::to_string(size - sizeof(trailer)));
  }
  return trailer;
}

void verify_checksum(int fd, const std::string& path, const SnapshotTrailer& trailer) {
  std::vector<std::byte> buffer(kIoBufferBytes);
  uint32_t crc = 0;
  for (uint64_t offset = 0; offset < trailer.length;) {
    const size_t want = size_t(std::min<uint64_t>(buffer.size(), trailer.length - offset));
    if (pread_full(fd, buffer.data(), want, offset) != ssize_t(want)) throw file_error("reading snapshot", path, errno);
    crc = crc32c(crc, buffer.data(), want);
    offset += want;
  }
  if (crc != trailer.crc) throw std::runtime_error(path + ": snapshot checksum mismatch");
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
      if (r < 0) throw file_error("reading snapshot", path_, errno);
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

uint64_t check_snapshot(const std::string& path) {
  const int raw = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (raw < 0) throw file_error("opening snapshot", path, errno);
  FileDescriptor fd(raw);
  const SnapshotTrailer trailer = read_trailer(fd.get(), path);
  verify_checksum(fd.get(), path, trailer);
  return trailer.length;
}

uint64_t load_snapshot(const std::string& path, const std::function<void(SnapshotSource&)>& read_state) {
  const int raw = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (raw < 0) throw file_error("opening snapshot", path, errno);
  FileDescriptor fd(raw);
  const SnapshotTrailer trailer = read_trailer(fd.get(), path);
  verify_checksum(fd.get(), path, trailer);
  SnapshotSource source(fd.get(), path, trailer.length);
  read_state(source);
  if (source.remaining() != 0) {
    throw std::runtime_error(path + ": read_state left " + std::to_string(source.remaining()) + " of " +
                             std::to_string(trailer.length) + " snapshot bytes unread");
  }
  return trailer.length;
}

// ---------------------------------------------------------------------------------------
// SnapshotWriter.

pid_t SnapshotWriter::start(uint64_t n, const std::function<void(SnapshotSink&)>& write_state) {
  if (child_ > 0) throw std::logic_error("journal " + dir_ + ": a snapshot is already in flight");
  if (buffer_.empty()) buffer_.resize(kIoBufferBytes);
  path_ = dir_ + "/" + snapshot_name(n);
  tmp_path_ = path_ + ".tmp";
  int pipe_fds[2];
  if (::pipe2(pipe_fds, O_CLOEXEC | O_NONBLOCK) != 0) throw file_error("pipe for snapshot", path_, errno);
  const double start = now_seconds();
  parent_pid_ = ::getpid();
  const pid_t pid = ::fork();
  if (pid == 0) run_child(pipe_fds[1], write_state);  // never returns
  const int fork_errno = errno;
  last_fork_seconds_ = now_seconds() - start;
  ::close(pipe_fds[1]);
  if (pid < 0) {
    ::close(pipe_fds[0]);
    throw file_error("fork for snapshot", path_, fork_errno);
  }
  child_ = pid;
  child_errors_ = pipe_fds[0];
  segment_ = n;
  return pid;
}

// In the child: only this thread exists. No spdlog, no ZeroMQ, no locks; exits, never
// returns or throws into the caller's stack.
void SnapshotWriter::run_child(int error_pipe, const std::function<void(SnapshotSink&)>& write_state) {
  // Die with the shard: an orphaned writer would race the restarted shard's recovery
  // (which owns the directory then). If the shard died before this line, exit at once.
  ::prctl(PR_SET_PDEATHSIG, SIGKILL);
  if (::getppid() != parent_pid_) ::_exit(1);
  const char* tmp = tmp_path_.c_str();
  const int fd = ::open(tmp, O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  if (fd < 0) child_fail_errno(error_pipe, nullptr, "creating", tmp);
  close_inherited(fd, error_pipe);
  try {
    SnapshotSink sink(fd, buffer_);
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
  if (::rename(tmp, path_.c_str()) != 0) child_fail_errno(error_pipe, tmp, "renaming", tmp);
  if (!fsync_dir(dir_.c_str())) child_fail_errno(error_pipe, nullptr, "fsync", dir_.c_str());
  ::_exit(0);
}

bool SnapshotWriter::poll(Outcome& outcome) {
  if (child_ <= 0) return false;
  int status = 0;
  const pid_t r = ::waitpid(child_, &status, WNOHANG);
  if (r == 0 || (r < 0 && errno == EINTR)) return false;
  outcome = finish(status, r < 0 ? errno : 0);
  return true;
}

bool SnapshotWriter::wait(Outcome& outcome) {
  if (child_ <= 0) return false;
  int status = 0;
  pid_t r;
  do {
    r = ::waitpid(child_, &status, 0);
  } while (r < 0 && errno == EINTR);
  outcome = finish(status, r < 0 ? errno : 0);
  return true;
}

SnapshotWriter::Outcome SnapshotWriter::finish(int status, int wait_error) {
  char message[1024];
  ssize_t got = ::read(child_errors_, message, sizeof(message) - 1);
  message[std::max<ssize_t>(got, 0)] = '\0';
  ::close(child_errors_);
  child_errors_ = -1;
  child_ = -1;

  Outcome outcome{wait_error == 0 && WIFEXITED(status) && WEXITSTATUS(status) == 0, segment_, ""};
  if (outcome.ok) return outcome;
  if (wait_error != 0) {
    outcome.error = std::string("waitpid: ") + std::strerror(wait_error);  // e.g. SIGCHLD ignored: ECHILD
  } else if (WIFSIGNALED(status)) {
    outcome.error = "killed by signal " + std::to_string(WTERMSIG(status));
  } else {
    outcome.error = "exit status " + std::to_string(WEXITSTATUS(status));
  }
  if (message[0] != '\0') outcome.error += ": " + std::string(message);
  ::unlink(tmp_path_.c_str());
  return outcome;
}

}  // namespace polyak::replay
