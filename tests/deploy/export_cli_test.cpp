// `polyak export RUN_DIR --out FILE`: writes the newest checkpoint's actor as ONNX and exits
// 0; a missing run directory is bad usage (2); a run without a checkpoint and an unwritable
// --out fail (1), each naming what is wrong.
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cstdio>
#include <filesystem>
#include <string>
#include <unistd.h>

#include "learner/checkpoint.h"
#include "learner/td3.h"
#include "learner/onnx_export.h"
#include "tests/support/command.h"
#include "tests/support/files.h"

namespace {
namespace fs = std::filesystem;
using ::testing::HasSubstr;

struct Result {
  int status;
  std::string output;
};

Result polyak_export(const std::string& args) {
  const auto out = polyak::test::run_command(std::string(POLYAK_BIN_DIR) + "/polyak export " + args);
  return {out.status, out.text};
}

class ExportCliTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() / ("polyak-export-cli-" + std::to_string(getpid()));
    fs::remove_all(dir_);
    fs::create_directories(dir_);
  }
  void TearDown() override { fs::remove_all(dir_); }
  // A Pendulum-v1 run with one checkpoint.
  fs::path make_run() {
    polyak::learner::Td3Options o;
    o.obs_dim = 3;
    o.action_dim = 1;
    o.hidden = {8};
    o.batch_size = 4;
    polyak::learner::Td3 td3(o);
    const fs::path run = dir_ / "run";
    polyak::learner::save_run_checkpoint(run.string(), td3, {"Pendulum-v1", "td3", 0, 0}, 1);
    return run;
  }
  fs::path dir_;
};

TEST_F(ExportCliTest, WritesTheNewestCheckpointsActor) {
  const fs::path run = make_run();
  const auto r = polyak_export(run.string() + " --out " + (dir_ / "policy.onnx").string());
  ASSERT_EQ(r.status, 0) << r.output;
  EXPECT_THAT(r.output, HasSubstr("observation (batch x 3) -> action (batch x 1)"));
  const auto policy = polyak::learner::load_policy(polyak::learner::newest_checkpoint(run.string()));
  EXPECT_EQ(polyak::test::slurp(dir_ / "policy.onnx"), polyak::learner::onnx_model(*policy));
}

TEST_F(ExportCliTest, TakesACheckpointDirectoryToo) {
  const fs::path checkpoint = polyak::learner::newest_checkpoint(make_run().string());
  const auto r = polyak_export(checkpoint.string() + " --out " + (dir_ / "policy.onnx").string());
  ASSERT_EQ(r.status, 0) << r.output;
  EXPECT_TRUE(fs::file_size(dir_ / "policy.onnx") > 0);
}

TEST_F(ExportCliTest, AMissingRunDirectoryIsBadUsage) {
  const auto r = polyak_export((dir_ / "absent").string() + " --out " + (dir_ / "policy.onnx").string());
  EXPECT_EQ(r.status, 2) << r.output;
  EXPECT_THAT(r.output, HasSubstr((dir_ / "absent").string() + " is not a directory"));
  EXPECT_FALSE(fs::exists(dir_ / "policy.onnx"));
}

TEST_F(ExportCliTest, ARunWithoutACheckpointFails) {
  fs::create_directories(dir_ / "empty" / "checkpoints" / "000000000005");  // torn: no MANIFEST
  const auto r = polyak_export((dir_ / "empty").string() + " --out " + (dir_ / "policy.onnx").string());
  EXPECT_EQ(r.status, 1) << r.output;
  EXPECT_THAT(r.output, HasSubstr("holds no complete checkpoint"));
  EXPECT_FALSE(fs::exists(dir_ / "policy.onnx"));
}

TEST_F(ExportCliTest, AnUnwritableOutFailsNamingIt) {
  const fs::path run = make_run();
  const auto r = polyak_export(run.string() + " --out " + (dir_ / "no-such-dir" / "policy.onnx").string());
  EXPECT_EQ(r.status, 1) << r.output;
  EXPECT_THAT(r.output, HasSubstr("cannot write " + (dir_ / "no-such-dir" / "policy.onnx").string()));
}

}  // namespace
