#include "replay/checkpointing/manifest.h"

#include <fcntl.h>

#include <cerrno>
#include <cstdio>
#include <stdexcept>
#include <string_view>

#include "common/atomic_file.h"
#include "common/crc32c.h"
#include "replay/checkpointing/shard_directory.h"

namespace polyak::replay {
namespace {

constexpr size_t kMaxManifestBytes = 4096;
constexpr std::string_view kManifestFirstLine = "polyak-replay-journal 1\n";

}  // namespace

std::string manifest_text(uint64_t first_segment) {
  std::string body(kManifestFirstLine);
  body += "snapshot " + snapshot_name(first_segment) + "\n";
  body += "first_segment " + std::to_string(first_segment) + "\n";
  char crc_line[32];
  std::snprintf(crc_line, sizeof(crc_line), "crc32c %08x\n", crc32c(0, body.data(), body.size()));
  return body + crc_line;
}

std::optional<uint64_t> read_manifest(const std::string& dir) {
  const std::string path = dir + "/" + kManifestName;
  const int raw = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (raw < 0) {
    if (errno == ENOENT) return std::nullopt;
    throw file_error("opening", path, errno);
  }
  FileDescriptor fd(raw);
  std::string text(kMaxManifestBytes + 1, '\0');
  const ssize_t n = pread_full(fd.get(), text.data(), text.size(), 0);
  if (n < 0) throw file_error("reading", path, errno);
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

void write_manifest(const std::string& dir, uint64_t first_segment, bool sync) {
  // write_file_atomically's temporary is MANIFEST.tmp, the name recovery clears.
  write_file_atomically(dir + "/" + kManifestName, manifest_text(first_segment), {.sync = sync});
}

}  // namespace polyak::replay
