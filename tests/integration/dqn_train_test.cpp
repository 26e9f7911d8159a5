// The discretised DQN through the real entry point: `polyak train` with the zoo's Pendulum
// entry (2 actors with Ape-X epsilons, 2 shards, prioritized 3-step replay, 11 torque bins),
// cut to 10000 environment steps, learns Pendulum; `polyak eval` then reloads its Q head.
#include <gtest/gtest.h>

#include <unistd.h>

#include <filesystem>
#include <regex>
#include <sstream>
#include <string>

#include "tests/support/command.h"
#include "tests/support/files.h"
#include "tests/support/learning_run.h"

namespace {
namespace fs = std::filesystem;

TEST(DqnTrainIntegrationTest, TheZoosPendulumEntrySolvesPendulumIn10000StepsAndEvalReloadsIt) {
  const fs::path dir = fs::temp_directory_path() / ("polyak-dqn-it-" + std::to_string(getpid()));
  fs::remove_all(dir);
  const std::string bin = std::string(POLYAK_BIN_DIR) + "/polyak";
  const auto train = polyak::test::run_command(bin + " train " + POLYAK_SOURCE_DIR +
                                               "/deploy/configs/pendulum-dqn.toml --set run.runs_dir=\\\"" + dir.string() +
                                               "\\\" --set run.name=dqn --set run.total_env_steps=10000 --progress never");
  ASSERT_EQ(train.status, 0) << train.text;
  // Random actions score about -1200 on Pendulum; a swung-up, balanced pendulum about -150.
  // Seeds 0-4 of pendulum-dqn.toml first reached >= -200 at 2000-4512 steps (issue 17, four
  // updates per env step), but the 11-torque policy's evaluations then swing between about
  // -110 and -250 (seed 0 ended one 6000-step run at -218): the run must have solved the task
  // at its best evaluation (RUN/best) and still be far above random at its end.
  std::istringstream best(polyak::test::slurp(dir / "dqn" / "best" / "EVAL"));
  double best_return = -1e9;
  best >> best_return;
  EXPECT_GE(best_return, -200.0) << train.text;
  EXPECT_GE(polyak::test::final_eval_return(train.text), -400.0) << train.text;
  EXPECT_GE(polyak::test::final_eval_steps(train.text), 10000) << train.text;
  const std::string config = polyak::test::slurp(dir / "dqn" / "config.toml");
  EXPECT_NE(config.find("algo = \"dqn\""), std::string::npos);
  EXPECT_NE(config.find("dqn_bins = 11"), std::string::npos);
  // The checkpoint's policy is the Q network under its branching head: eval acts greedily.
  const auto eval = polyak::test::run_command(bin + " eval " + (dir / "dqn").string() + " --episodes 3");
  ASSERT_EQ(eval.status, 0) << eval.text;
  std::smatch e;
  ASSERT_TRUE(std::regex_search(eval.text, e, std::regex(R"((-?[0-9]+\.[0-9]+) ± )"))) << eval.text;
  EXPECT_GE(std::stod(e[1]), -400.0) << eval.text;
  fs::remove_all(dir);
}

}  // namespace
