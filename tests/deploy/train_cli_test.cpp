// `polyak train` refuses bad input with exit code 2, a message naming what was wrong and
// what is allowed, and nothing left behind: no run directory for a refused new run, no
// file of a resumed run touched. None of these starts a process of a run.
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <string>

#include "tests/support/fake_run.h"
#include "tests/support/files.h"

namespace polyak {
namespace {
namespace fs = std::filesystem;
using ::testing::AllOf;
using ::testing::HasSubstr;
using ::testing::Not;
using test::run_polyak;

class TrainCliTest : public ::testing::Test {
 protected:
  TrainCliTest() : scratch_("train-cli") {}
  fs::path runs() const { return scratch_.path() / "runs"; }
  // `polyak train Pendulum-v1` into runs()/fresh with these extra arguments.
  test::Output train_new(const std::string& arguments) const {
    return run_polyak("train Pendulum-v1 --quiet --set run.runs_dir=" + runs().string() + " --set run.name=fresh " + arguments);
  }
  // A stopped run (config.toml and a checkpoint) to resume.
  fs::path stopped_run() const {
    const fs::path dir = runs() / "stopped";
    test::FakeRun::write(dir);
    return dir;
  }
  test::ScratchDir scratch_;
};

TEST_F(TrainCliTest, AnUnresolvableHostIsNamedBeforeAnythingIsWritten) {
  const auto out = train_new("--set network.transport=tcp --set network.host=no.such.host.invalid");
  EXPECT_EQ(out.status, 2) << out.text;
  EXPECT_THAT(out.text, AllOf(HasSubstr("network.host \"no.such.host.invalid\" cannot be resolved"), Not(HasSubstr("No such device"))));
  EXPECT_FALSE(fs::exists(runs() / "fresh"));
}

TEST_F(TrainCliTest, AReplayCapacityBeyondThisMachinesMemoryIsRefusedWithTheBytes) {
  const auto out = train_new("--set replay.capacity=1000000000000");
  EXPECT_EQ(out.status, 2) << out.text;
  // 10^12 Pendulum transitions of 54 bytes: 3 + 3 observation, 1 action, reward and
  // discount floats (36), two flag bytes, key and origin (16).
  EXPECT_THAT(out.text, AllOf(HasSubstr("replay.capacity 1000000000000"), HasSubstr("needs 54000000000000 bytes"),
                              HasSubstr("available (MemAvailable)")));
  EXPECT_FALSE(fs::exists(runs() / "fresh"));
}

TEST_F(TrainCliTest, OutOfRangeCountsSayTheirRangeInAFewWords) {
  for (const std::string arguments : {"--actors 0", "--shards 0", "--actors 100000"}) {
    const auto out = train_new(arguments);
    EXPECT_EQ(out.status, 2) << out.text;
    EXPECT_THAT(out.text, HasSubstr("not in range 1 to ")) << arguments;
    EXPECT_LT(out.text.size(), 300u) << out.text;  // CLI11's PositiveNumber printed a 309-digit bound
  }
  EXPECT_FALSE(fs::exists(runs()));
}

TEST_F(TrainCliTest, AHugeSetValueIsNotEchoedWhole) {
  const auto out = train_new("--set learner.gamma=" + std::string(100 * 1024, '9') + "x");
  EXPECT_EQ(out.status, 2);
  EXPECT_THAT(out.text, AllOf(HasSubstr("learner.gamma"), HasSubstr("... (102401 bytes)")));
  EXPECT_LT(out.text.size(), 1000u);
  EXPECT_FALSE(fs::exists(runs()));
}

TEST_F(TrainCliTest, AHugeFlagValueIsNamedByItsStartAndLengthNotEchoedWhole) {
  for (const std::string flag : {"--seed", "--actors", "--shards"}) {
    const auto out = train_new(flag + " 7" + std::string(5000, 'x'));
    EXPECT_EQ(out.status, 2) << flag;
    EXPECT_THAT(out.text, AllOf(HasSubstr(flag), HasSubstr("... (5001 bytes)"))) << out.text;
    EXPECT_LT(out.text.size(), 400u) << out.text;
  }
  EXPECT_FALSE(fs::exists(runs()));
}

TEST_F(TrainCliTest, ARunNameThatIsAPathOrHoldsControlCharactersIsRefused) {
  for (const std::string name : {"../escaped", "a/b", "\"tab\there\""}) {
    const auto out = run_polyak("train Pendulum-v1 --quiet --set run.runs_dir=" + runs().string() + " --set run.name=" + name);
    EXPECT_EQ(out.status, 2) << out.text;
    EXPECT_THAT(out.text, HasSubstr("allowed: letters, digits, '-', '_' and '.'")) << name;
  }
  EXPECT_FALSE(fs::exists(runs()));
  EXPECT_FALSE(fs::exists(scratch_.path() / "escaped"));
}

// The resumed run keeps what its checkpoints and replay were made with: a --set that changes
// it is refused before config.toml (or anything else) is rewritten, so a plain --resume
// still works afterwards.
TEST_F(TrainCliTest, AnIncompatibleSetOnResumeIsRefusedWithoutTouchingTheRun) {
  const fs::path run = stopped_run();
  const std::string config_before = test::slurp(run / "config.toml");
  const auto out = run_polyak("train --quiet --resume " + run.string() + " --set learner.hidden=[32,32] --set topology.shards=2");
  EXPECT_EQ(out.status, 2) << out.text;
  EXPECT_THAT(out.text, AllOf(HasSubstr("learner.hidden is [16, 16] there, --set makes it [32, 32]"),
                              HasSubstr("topology.shards is 1 there, --set makes it 2"), HasSubstr("nothing was changed")));
  EXPECT_EQ(test::slurp(run / "config.toml"), config_before);
  EXPECT_FALSE(fs::exists(run / "command.txt"));
  EXPECT_FALSE(fs::exists(run / "lock"));
}

TEST_F(TrainCliTest, AGarbageLineInTheMetricsIsNamedByFileLineAndColumnOnResume) {
  const fs::path run = stopped_run();
  std::ofstream(run / "metrics.csv") << "wall_s,env_steps\n1.5,100\n\x01garbage,200\n";
  const auto out = run_polyak("train --quiet --resume " + run.string());
  EXPECT_EQ(out.status, 2) << out.text;
  EXPECT_THAT(out.text, AllOf(HasSubstr((run / "metrics.csv").string() + ":3:1: wall_s"), HasSubstr("is not a number"),
                              Not(HasSubstr("stod"))));
  EXPECT_FALSE(fs::exists(run / "command.txt"));
  EXPECT_FALSE(fs::exists(run / "lock"));  // refused while laying the run out, after taking its lock
}

}  // namespace
}  // namespace polyak
