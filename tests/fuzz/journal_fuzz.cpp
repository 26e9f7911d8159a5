// Any bytes as the last journal segment of a shard directory: recovery replays the good
// prefix and cuts the rest, or refuses with std::runtime_error; never crashes.
#include <unistd.h>

#include <cstdint>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <stdexcept>

#include "replay/checkpointing/journal.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  static const std::string dir = [] {
    char name[] = "/tmp/polyak-fuzz-journal-XXXXXX";
    if (!mkdtemp(name)) std::abort();
    return std::string(name);
  }();
  std::filesystem::remove_all(dir);
  std::filesystem::create_directories(dir);
  std::ofstream(dir + "/log-0000000000000001.bin", std::ios::binary).write(reinterpret_cast<const char*>(data), std::streamsize(size));
  uint64_t records = 0;
  try {
    const auto r = polyak::replay::Journal::recover(
        dir, [](polyak::replay::SnapshotSource&) {},
        [&](uint32_t, std::span<const std::byte> payload) { records += payload.size() > 0; });
    if (r.records < records) std::abort();
  } catch (const std::runtime_error&) {
  }
  return 0;
}
