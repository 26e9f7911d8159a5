// eval.confirm_episodes: a run keeps as RUN/best only an evaluation confirmed on more
// episodes, scored by the mean over all of them; `polyak eval --checkpoint best` on those
// same episode starts (episodes 0 .. episodes + confirm_episodes - 1 of the run's seed) gives
// that score back.
#include <gtest/gtest.h>
#include <unistd.h>

#include <cmath>
#include <filesystem>
#include <regex>
#include <sstream>
#include <string>
#include <vector>

#include "tests/support/command.h"
#include "tests/support/files.h"
#include "tests/support/learning_run.h"

namespace {
namespace fs = std::filesystem;

TEST(BestCheckpointIntegrationTest, OnlyAConfirmedEvaluationBecomesTheBestWithItsConfirmedMean) {
  const fs::path dir = fs::temp_directory_path() / ("polyak-best-it-" + std::to_string(getpid()));
  fs::remove_all(dir);
  const std::string bin = std::string(POLYAK_BIN_DIR) + "/polyak";
  const auto train = polyak::test::run_command(
      bin + " train " + POLYAK_SOURCE_DIR + "/deploy/configs/pendulum-td3-fast.toml --set run.runs_dir=\\\"" +
      dir.string() + "\\\" --set run.name=best --set run.total_env_steps=3000 --set eval.episodes=4" +
      " --set eval.confirm_episodes=6 --progress never");
  ASSERT_EQ(train.status, 0) << train.text;
  const std::string log = polyak::test::slurp(dir / "best" / "logs" / "learner.log");
  // Every "confirmed on 10 episodes: return M" line; the first evaluation is always confirmed.
  std::vector<double> confirmed;
  const std::regex line(R"(confirmed on 10 episodes: return (-?[0-9]+\.[0-9]))");
  for (std::sregex_iterator i(log.begin(), log.end(), line), end; i != end; ++i) confirmed.push_back(std::stod((*i)[1]));
  ASSERT_FALSE(confirmed.empty()) << log;
  std::istringstream best_line(polyak::test::slurp(dir / "best" / "best" / "EVAL"));
  double best = 0;
  ASSERT_TRUE(best_line >> best);
  double largest = -1e300;
  for (double c : confirmed) largest = std::max(largest, c);
  EXPECT_NEAR(best, largest, 0.05 + 1e-9) << log;  // the log prints one decimal
  // Played again on the same ten starts: the confirmed mean, up to the order of sums.
  const auto eval = polyak::test::run_command(bin + " eval " + (dir / "best").string() + " --checkpoint best --episodes 10 --seed 0");
  ASSERT_EQ(eval.status, 0) << eval.text;
  std::smatch m;
  ASSERT_TRUE(std::regex_search(eval.text, m, std::regex(R"((-?[0-9]+\.[0-9]+) ± )"))) << eval.text;
  EXPECT_NEAR(std::stod(m[1]), best, 0.5) << eval.text;
  fs::remove_all(dir);
}

}  // namespace
