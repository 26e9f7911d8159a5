#include "replay/checkpointing/shard_directory.h"

#include <unistd.h>

#include <spdlog/spdlog.h>

#include <algorithm>
#include <cerrno>
#include <cinttypes>
#include <cstdio>
#include <cstring>
#include <filesystem>

#include "replay/checkpointing/manifest.h"

namespace polyak::replay {
namespace {

std::string numbered(const char* prefix, uint64_t n, const char* suffix) {
  char name[64];
  std::snprintf(name, sizeof(name), "%s%016" PRIu64 "%s", prefix, n, suffix);
  return name;
}

}  // namespace

std::string segment_name(uint64_t n) { return numbered("log-", n, ".bin"); }
std::string snapshot_name(uint64_t n) { return numbered("snapshot-", n, ".bin"); }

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

DirectoryListing list_shard_directory(const std::string& dir) {
  DirectoryListing listing;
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

bool remove_obsolete(const std::string& path) {
  if (::unlink(path.c_str()) == 0) return true;
  if (errno != ENOENT) spdlog::warn("journal: cannot delete obsolete {}: {}", path, std::strerror(errno));
  return false;
}

}  // namespace polyak::replay
