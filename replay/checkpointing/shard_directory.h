// The files of one shard's data directory, by name (see journal.h for what they hold):
//   log-<16-digit segment>.bin, snapshot-<16-digit N>.bin, MANIFEST, SETTINGS, and the
//   .tmp leftovers of writes a crash interrupted.
// Listing and deleting them; nothing here reads or writes their contents.
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

namespace polyak::replay {

std::string segment_name(uint64_t n);   // "log-0000000000000007.bin"
std::string snapshot_name(uint64_t n);  // "snapshot-0000000000000007.bin"

// "log-0000000000000007.bin" -> 7 for prefix "log-", suffix ".bin"; exactly 16 digits.
std::optional<uint64_t> parse_numbered(std::string_view name, std::string_view prefix, std::string_view suffix);

struct DirectoryListing {
  std::vector<uint64_t> segments;   // sorted
  std::vector<uint64_t> snapshots;  // sorted
  std::vector<std::string> tmp_files;  // MANIFEST.tmp and snapshot-<N>.bin.tmp
};
// Throws std::filesystem::filesystem_error when `dir` cannot be read.
DirectoryListing list_shard_directory(const std::string& dir);

// Deletes an obsolete file; a failure only costs disk space, so it is logged, not thrown.
// True when the file was deleted.
bool remove_obsolete(const std::string& path);

}  // namespace polyak::replay
