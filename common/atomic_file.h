// Durable files: every file Polyak must find whole after a crash (checkpoints, the replay
// manifest and settings, a run's config and CSV rewrites) is written through here.
//
// write_file_atomically: the bytes go to PATH.tmp in the same directory, are fsync'd, the
// temporary is renamed over PATH (rename is atomic on POSIX file systems), and the
// directory is fsync'd so the rename itself survives a power cut. A reader sees the old
// file or the new one, never a mixture; on any failure the temporary is removed and PATH is
// untouched. Errors throw FileError naming the operation, the path and errno's text.
//
// The raw helpers below are async-signal-safe (open, write, fsync, close, rename only):
// a forked child may use them (the replay shard's snapshot writer does).
#pragma once

#include <sys/types.h>

#include <cstddef>
#include <cstdint>
#include <span>
#include <stdexcept>
#include <string>
#include <string_view>

namespace polyak {

struct FileError : std::runtime_error {
  using std::runtime_error::runtime_error;
};

// The error for `operation` ("writing", "fsync", ...) on `path` with errno value `err`:
// "<operation> <path>: <strerror(err)>".
FileError file_error(std::string_view operation, std::string_view path, int err);

struct AtomicWriteOptions {
  bool sync = true;   // fsync the file and its directory (off: atomic, not crash-durable)
  mode_t mode = 0644; // of the new file
};

// Replaces (or creates) `path` with `bytes`, atomically; durably with options.sync.
// Throws FileError; PATH is then unchanged and no PATH.tmp is left behind.
void write_file_atomically(const std::string& path, std::span<const std::byte> bytes,
                           const AtomicWriteOptions& options = {});
void write_file_atomically(const std::string& path, std::string_view text,
                           const AtomicWriteOptions& options = {});

// Makes creations, renames and removals inside `dir` durable. Throws FileError.
void fsync_directory(const std::string& dir);

// The whole file as bytes. Throws FileError (naming the path and errno) when it cannot.
std::string read_file(const std::string& path);

// Raw, child-safe helpers: false (or -1) with errno set on failure; EINTR retried.
bool write_all(int fd, const void* data, size_t n);
bool fsync_dir(const char* dir);
// Reads up to n bytes at `offset`; fewer only at end of file. -1 with errno set.
ssize_t pread_full(int fd, void* data, size_t n, uint64_t offset);
// Untranslated, lock-free errno text: usable in a forked child, where strerror's locale
// lookup might wait on a lock another thread held at the fork.
const char* errno_text(int err);

// The size of the open file `fd` (named `path` in the error). Throws FileError.
uint64_t file_size(int fd, const std::string& path);

// Owns one open file descriptor and closes it (errors ignored: for files read, or written
// and already fsync'd). Neither copied nor moved.
class FileDescriptor {
 public:
  explicit FileDescriptor(int fd) : fd_(fd) {}
  ~FileDescriptor();
  FileDescriptor(const FileDescriptor&) = delete;
  FileDescriptor& operator=(const FileDescriptor&) = delete;
  int get() const { return fd_; }

 private:
  int fd_;
};

}  // namespace polyak
