// The MANIFEST: the marker that names a shard directory's checkpoint, byte for byte the
// format existing directories hold.
#include "replay/checkpointing/manifest.h"

#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <stdexcept>
#include <string>

#include "common/atomic_file.h"
#include "tests/support/files.h"

namespace polyak::replay {
namespace {

TEST(ManifestTest, TextIsTheFormatExistingDirectoriesHold) {
  const std::string text = manifest_text(7);
  EXPECT_EQ(text.substr(0, text.rfind("crc32c ")),
            "polyak-replay-journal 1\n"
            "snapshot snapshot-0000000000000007.bin\n"
            "first_segment 7\n");
  EXPECT_EQ(text.size() - text.rfind("crc32c "), 16u);  // "crc32c " + 8 hex digits + "\n"
}

TEST(ManifestTest, WrittenAtomicallyAndReadBack) {
  TempDir dir;
  const std::string d = dir.path().string();
  EXPECT_EQ(read_manifest(d), std::nullopt);             // none yet: no checkpoint
  write_manifest(d, 12, /*sync=*/true);
  EXPECT_EQ(read_manifest(d), 12u);
  EXPECT_FALSE(std::filesystem::exists(d + "/" + kManifestTmpName));
  write_manifest(d, 13, true);                           // replaced
  EXPECT_EQ(read_manifest(d), 13u);
  EXPECT_EQ(read_file(d + "/" + kManifestName), manifest_text(13));
}

TEST(ManifestTest, RefusesACorruptManifestNamingIt) {
  TempDir dir;
  const std::string d = dir.path().string();
  std::string text = manifest_text(3);
  text[text.find("first_segment 3")] = 'F';             // checksum no longer matches
  std::ofstream(d + "/" + kManifestName) << text;
  try {
    read_manifest(d);
    FAIL() << "expected std::runtime_error";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("MANIFEST: malformed manifest"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace polyak::replay
