#include "common/atomic_file.h"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <filesystem>

namespace polyak {

FileError file_error(std::string_view operation, std::string_view path, int err) {
  return FileError(std::string(operation) + " " + std::string(path) + ": " + std::strerror(err));
}

bool write_all(int fd, const void* data, size_t n) {
  const auto* p = static_cast<const char*>(data);
  while (n > 0) {
    const ssize_t w = ::write(fd, p, n);
    if (w < 0) {
      if (errno == EINTR) continue;
      return false;
    }
    if (w == 0) {
      errno = EIO;
      return false;
    }
    p += w;
    n -= size_t(w);
  }
  return true;
}

bool fsync_dir(const char* dir) {
  const int fd = ::open(dir, O_RDONLY | O_DIRECTORY | O_CLOEXEC);
  if (fd < 0) return false;
  const bool ok = ::fsync(fd) == 0;
  const int err = errno;
  ::close(fd);
  errno = err;
  return ok;
}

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

const char* errno_text(int err) {
  const char* text = strerrordesc_np(err);
  return text ? text : "unknown error";
}

uint64_t file_size(int fd, const std::string& path) {
  struct stat st {};
  if (::fstat(fd, &st) != 0) throw file_error("fstat", path, errno);
  return uint64_t(st.st_size);
}

FileDescriptor::~FileDescriptor() {
  if (fd_ >= 0) ::close(fd_);
}

void fsync_directory(const std::string& dir) {
  if (!fsync_dir(dir.c_str())) throw file_error("fsync", dir, errno);
}

void write_file_atomically(const std::string& path, std::span<const std::byte> bytes,
                           const AtomicWriteOptions& options) {
  const std::string tmp = path + ".tmp";
  const int fd = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, options.mode);
  if (fd < 0) throw file_error("creating", tmp, errno);
  auto fail = [&](std::string_view operation, const std::string& what) {
    const int err = errno;
    ::unlink(tmp.c_str());
    return file_error(operation, what, err);
  };
  if (!write_all(fd, bytes.data(), bytes.size())) {
    const FileError e = fail("writing", tmp);
    ::close(fd);
    throw e;
  }
  if (options.sync && ::fsync(fd) != 0) {
    const FileError e = fail("fsync", tmp);
    ::close(fd);
    throw e;
  }
  if (::close(fd) != 0) throw fail("closing", tmp);
  if (::rename(tmp.c_str(), path.c_str()) != 0) throw fail("renaming to", path);
  if (options.sync) {
    const std::string dir = std::filesystem::path(path).parent_path().string();
    fsync_directory(dir.empty() ? "." : dir);
  }
}

void write_file_atomically(const std::string& path, std::string_view text, const AtomicWriteOptions& options) {
  write_file_atomically(path, std::as_bytes(std::span(text.data(), text.size())), options);
}

std::string read_file(const std::string& path) {
  const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) throw file_error("opening", path, errno);
  std::string out;
  char buffer[65536];
  for (;;) {
    const ssize_t r = ::read(fd, buffer, sizeof buffer);
    if (r < 0) {
      if (errno == EINTR) continue;
      const int err = errno;
      ::close(fd);
      throw file_error("reading", path, err);
    }
    if (r == 0) break;
    out.append(buffer, size_t(r));
  }
  ::close(fd);
  return out;
}

}  // namespace polyak
