// D4PG through the real entry point: `polyak train` with the zoo's Pendulum entry (2 actors,
// 2 shards, prioritized 3-step replay), cut to 10000 environment steps, learns Pendulum.
#include <gtest/gtest.h>

#include <unistd.h>

#include <filesystem>
#include <string>

#include "tests/support/command.h"
#include "tests/support/files.h"
#include "tests/support/learning_run.h"

namespace {
namespace fs = std::filesystem;

TEST(D4pgTrainIntegrationTest, TheZoosPendulumEntryLearnsPendulumIn10000Steps) {
  const fs::path dir = fs::temp_directory_path() / ("polyak-d4pg-it-" + std::to_string(getpid()));
  fs::remove_all(dir);
  const std::string command = std::string(POLYAK_BIN_DIR) + "/polyak train " + POLYAK_SOURCE_DIR +
                              "/deploy/configs/pendulum-d4pg.toml --set run.runs_dir=\\\"" + dir.string() +
                              "\\\" --set run.name=d4pg --set run.total_env_steps=10000 --progress never";
  const auto train = polyak::test::run_command(command);
  ASSERT_EQ(train.status, 0) << train.text;
  // Random actions score about -1200 on Pendulum; a swung-up, balanced pendulum about -150.
  // Seed 0 of pendulum-d4pg.toml reached -142 at 10000 steps on a shared 2-core machine.
  EXPECT_GE(polyak::test::final_eval_return(train.text), -200.0) << train.text;
  EXPECT_GE(polyak::test::final_eval_steps(train.text), 10000) << train.text;
  const std::string config = polyak::test::slurp(dir / "d4pg" / "config.toml");
  EXPECT_NE(config.find("algo = \"d4pg\""), std::string::npos);
  EXPECT_NE(config.find("d4pg_v_min = -820.0"), std::string::npos);
  fs::remove_all(dir);
}

}  // namespace
