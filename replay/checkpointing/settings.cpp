#include "replay/checkpointing/settings.h"

#include <filesystem>
#include <stdexcept>

#include "common/atomic_file.h"

namespace polyak::replay {

void check_or_write_settings(const std::string& dir, const std::string& settings) {
  namespace fs = std::filesystem;
  fs::create_directories(dir);
  const std::string path = (fs::path(dir) / "SETTINGS").string();
  if (!fs::exists(path)) {
    write_file_atomically(path, settings);
    return;
  }
  const std::string theirs = read_file(path);
  if (theirs != settings) {
    throw std::runtime_error("replay data directory " + dir + " was written with\n" + theirs +
                             "but this shard is configured with\n" + settings +
                             "use the same replay settings, or another data directory");
  }
}

}  // namespace polyak::replay
