// Atomic, durable file replacement: the new bytes or the old file, never a mixture, and no
// temporary left behind when it fails.
#include "common/atomic_file.h"

#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>

#include "tests/support/files.h"

namespace polyak {
namespace {
namespace fs = std::filesystem;

TEST(AtomicFileTest, CreatesThenReplacesTheWholeFile) {
  const TempDir dir;
  const std::string path = (dir.path() / "state.txt").string();
  write_file_atomically(path, std::string_view("first version, longer than the second"));
  EXPECT_EQ(read_file(path), "first version, longer than the second");
  write_file_atomically(path, std::string_view("second"));
  EXPECT_EQ(read_file(path), "second");  // no tail of the longer first version
  EXPECT_FALSE(fs::exists(path + ".tmp"));
}

TEST(AtomicFileTest, AFailedRenameLeavesTheTargetAndNoTemporary) {
  const TempDir dir;
  const fs::path target = dir.path() / "occupied";
  fs::create_directories(target / "child");  // a non-empty directory cannot be renamed over
  EXPECT_THROW(write_file_atomically(target.string(), std::string_view("x")), FileError);
  EXPECT_TRUE(fs::is_directory(target / "child"));
  EXPECT_FALSE(fs::exists(target.string() + ".tmp"));
}

TEST(AtomicFileTest, ErrorsNameThePathAndTheSystemsReason) {
  const TempDir dir;
  const std::string path = (dir.path() / "no-such-dir" / "f").string();
  try {
    write_file_atomically(path, std::string_view("x"));
    FAIL() << "expected a FileError";
  } catch (const FileError& e) {
    EXPECT_NE(std::string(e.what()).find(path + ".tmp"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("No such file or directory"), std::string::npos) << e.what();
  }
  try {
    (void)read_file(path);
    FAIL() << "expected a FileError";
  } catch (const FileError& e) {
    EXPECT_NE(std::string(e.what()).find("opening " + path + ": No such file"), std::string::npos) << e.what();
  }
}

TEST(AtomicFileTest, TheModeIsTheOneAskedFor) {
  const TempDir dir;
  const std::string path = (dir.path() / "secret").string();
  write_file_atomically(path, std::string_view("k"), {.sync = true, .mode = 0600});
  EXPECT_EQ(fs::status(path).permissions() & fs::perms::all, fs::perms::owner_read | fs::perms::owner_write);
}

}  // namespace
}  // namespace polyak
