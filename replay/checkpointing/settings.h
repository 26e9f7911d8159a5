// The SETTINGS file of a shard's data directory: the settings that fix what its journal and
// snapshots mean (capacity, dimensions, selector), written once when the directory is first
// used (atomically and durably: common/atomic_file.h). A shard configured otherwise refuses
// the directory, even before its first snapshot.
#pragma once

#include <string>

namespace polyak::replay {

// Creates `dir` if needed. Without dir/SETTINGS, writes `settings` there; with one, throws
// std::runtime_error showing both unless it holds exactly `settings`. Throws FileError
// when the file cannot be read or written.
void check_or_write_settings(const std::string& dir, const std::string& settings);

}  // namespace polyak::replay
