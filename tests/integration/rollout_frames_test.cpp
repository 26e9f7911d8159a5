// `polyak rollout --frames DIR`: one PNG per step, t = 0 included, of the environment's
// frame size; a directory that cannot be created is an error naming it.
#include <gtest/gtest.h>
#include <unistd.h>

#include <array>
#include <cstdint>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <string>

#include "tests/support/command.h"

namespace {
namespace fs = std::filesystem;

int run(const std::string& command, std::string* output = nullptr) {
  const auto out = polyak::test::run_command(command);
  if (output) *output = out.text;
  return out.status;
}

// Width and height from a PNG's IHDR chunk, or {0, 0} when the file is not a PNG.
std::array<uint32_t, 2> png_size(const fs::path& path) {
  std::ifstream in(path, std::ios::binary);
  std::array<unsigned char, 24> head{};
  in.read(reinterpret_cast<char*>(head.data()), head.size());
  if (!in || head[0] != 0x89 || std::string(head.begin() + 1, head.begin() + 4) != "PNG" ||
      std::string(head.begin() + 12, head.begin() + 16) != "IHDR") {
    return {0, 0};
  }
  const auto be32 = [&](int at) {
    return uint32_t(head[at]) << 24 | uint32_t(head[at + 1]) << 16 | uint32_t(head[at + 2]) << 8 | head[at + 3];
  };
  return {be32(16), be32(20)};
}

class RolloutFramesTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() / ("polyak-frames-" + std::to_string(getpid()) + "-" +
                                        ::testing::UnitTest::GetInstance()->current_test_info()->name());
    fs::remove_all(dir_);
    fs::create_directories(dir_);  // for the CSV; the frames directory is left to polyak
  }
  void TearDown() override { fs::remove_all(dir_); }
  fs::path dir_;
};

TEST_F(RolloutFramesTest, WritesOneFramePerStepIncludingTheReset) {
  const fs::path frames = dir_ / "frames" / "pendulum";  // parents are created too
  std::string log;
  ASSERT_EQ(run(std::string(POLYAK_BIN_DIR) + "/polyak rollout --env Pendulum-v1 --random --max-steps 5 --frames " +
                    frames.string() + " --out " + (dir_ / "x.csv").string(),
                &log),
            0)
      << log;
  int files = 0;
  for ([[maybe_unused]] const auto& entry : fs::directory_iterator(frames)) ++files;
  EXPECT_EQ(files, 6);  // t = 0 .. 5
  for (int t = 0; t <= 5; ++t) {
    char name[32];
    std::snprintf(name, sizeof name, "ep0_t%04d.png", t);
    EXPECT_EQ(png_size(frames / name), (std::array<uint32_t, 2>{500, 500})) << name;
  }
}

TEST_F(RolloutFramesTest, NamesFramesByEpisodeAndUsesTheEnvironmentsSize) {
  const fs::path frames = dir_ / "car";
  std::string log;
  ASSERT_EQ(run(std::string(POLYAK_BIN_DIR) + "/polyak rollout --env MountainCarContinuous-v0 --random --episodes 2 " +
                    "--max-steps 2 --frames " + frames.string() + " --out " + (dir_ / "x.csv").string(),
                &log),
            0)
      << log;
  for (const char* name : {"ep0_t0000.png", "ep0_t0002.png", "ep1_t0000.png", "ep1_t0002.png"}) {
    EXPECT_EQ(png_size(frames / name), (std::array<uint32_t, 2>{600, 400})) << name;
  }
  EXPECT_FALSE(fs::exists(frames / "ep1_t0003.png"));
}

TEST_F(RolloutFramesTest, ADirectoryThatCannotBeCreatedFailsNamingIt) {
  std::ofstream(dir_ / "file") << "not a directory\n";
  const fs::path frames = dir_ / "file" / "frames";
  std::string log;
  EXPECT_EQ(run(std::string(POLYAK_BIN_DIR) + "/polyak rollout --env Pendulum-v1 --random --max-steps 5 --frames " +
                    frames.string() + " --out " + (dir_ / "x.csv").string(),
                &log),
            1)
      << log;
  EXPECT_NE(log.find(frames.string()), std::string::npos) << log;
}

TEST_F(RolloutFramesTest, HelpDescribesTheFlag) {
  std::string log;
  EXPECT_EQ(run(std::string(POLYAK_BIN_DIR) + "/polyak rollout --help", &log), 0) << log;
  EXPECT_NE(log.find("--frames"), std::string::npos) << log;
}

}  // namespace
