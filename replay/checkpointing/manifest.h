// The MANIFEST of a shard directory: the marker that makes a snapshot a checkpoint. It
// names the current snapshot and N, the first log segment to replay after it, and is
// written last, atomically (common/atomic_file.h: MANIFEST.tmp, fsync, rename, directory
// fsync). No MANIFEST: no snapshot. A snapshot it does not name is not a checkpoint.
//
// Text, byte for byte:
//   polyak-replay-journal 1
//   snapshot snapshot-<N>.bin
//   first_segment <N>
//   crc32c <8 hex digits of the crc32c of the lines above>
#pragma once

#include <cstdint>
#include <optional>
#include <string>

namespace polyak::replay {

inline constexpr const char* kManifestName = "MANIFEST";
inline constexpr const char* kManifestTmpName = "MANIFEST.tmp";

// The MANIFEST's whole text for snapshot N.
std::string manifest_text(uint64_t first_segment);

// The N of dir/MANIFEST, or nullopt when there is none. Throws std::runtime_error naming
// the file when it is malformed (header, checksum, or a snapshot name that does not match
// N), FileError when it cannot be read.
std::optional<uint64_t> read_manifest(const std::string& dir);

// Replaces dir/MANIFEST atomically with the one for snapshot N; durably when `sync`.
// Throws FileError (the old MANIFEST then stands).
void write_manifest(const std::string& dir, uint64_t first_segment, bool sync);

}  // namespace polyak::replay
