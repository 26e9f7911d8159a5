// `polyak eval RUN_DIR`: one line per episode, then their mean ± population std; the same
// seed twice gives the same returns; --video writes the first episode as a looping GIF;
// a missing run, config or checkpoint is named, with exit code 2 (1 for a corrupt one).
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <regex>
#include <string>
#include <vector>

#include "tests/support/fake_run.h"
#include "tests/support/gif_file.h"

namespace polyak {
namespace {
namespace fs = std::filesystem;
using test::FakeRun;
using test::run_polyak;

struct Printed {
  std::vector<double> returns;
  std::vector<int> steps;
  double mean = NAN, std = NAN;
  int episodes = 0;
};

Printed parse(const std::string& text) {
  Printed p;
  const std::regex episode(R"((?:seed \d+|fresh) episode \d+: return (-?[0-9.]+), (\d+) steps)");
  for (auto it = std::sregex_iterator(text.begin(), text.end(), episode); it != std::sregex_iterator(); ++it) {
    p.returns.push_back(std::stod((*it)[1]));
    p.steps.push_back(std::stoi((*it)[2]));
  }
  std::smatch m;
  if (std::regex_search(text, m, std::regex(R"(eval return: (-?[0-9.]+) ± ([0-9.]+) over (\d+) episodes \(population std\))"))) {
    p.mean = std::stod(m[1]);
    p.std = std::stod(m[2]);
    p.episodes = std::stoi(m[3]);
  }
  return p;
}

class EvalCliTest : public ::testing::Test {
 protected:
  EvalCliTest() : scratch_("eval-cli") { FakeRun::write(run_dir()); }
  fs::path run_dir() const { return scratch_.path() / "run"; }
  std::string eval(const std::string& arguments) const { return "eval " + run_dir().string() + " " + arguments; }
  test::ScratchDir scratch_;
};

TEST_F(EvalCliTest, PrintsEveryEpisodeAndTheMeanOfThem) {
  const auto out = run_polyak(eval("--episodes 4 --max-steps 25"));
  ASSERT_EQ(out.status, 0) << out.text;
  const Printed p = parse(out.text);
  ASSERT_EQ(p.returns.size(), 4u) << out.text;
  EXPECT_EQ(p.episodes, 4);
  double mean = 0;
  for (double r : p.returns) mean += r / 4;
  EXPECT_NEAR(p.mean, mean, 1e-3) << out.text;  // printed to 3 decimals
  for (int s : p.steps) EXPECT_EQ(s, 25);
}

TEST_F(EvalCliTest, DefaultsToTheRunsEvaluationEpisodes) {
  const auto out = run_polyak(eval("--max-steps 5"));
  ASSERT_EQ(out.status, 0) << out.text;
  EXPECT_EQ(parse(out.text).episodes, FakeRun::kEvalEpisodes) << out.text;
}

// Without --seed the episodes are fresh: they start neither where the run's own evaluations
// did (its run.seed) nor where another seed's do, and they are the same every time.
TEST_F(EvalCliTest, WithoutASeedTheEpisodesStartWhereNoEvaluationOfTheRunDid) {
  const auto fresh = run_polyak(eval("--episodes 3 --max-steps 40"));
  ASSERT_EQ(fresh.status, 0) << fresh.text;
  EXPECT_NE(fresh.text.find("fresh episode 2:"), std::string::npos) << fresh.text;
  EXPECT_EQ(parse(run_polyak(eval("--episodes 3 --max-steps 40")).text).returns, parse(fresh.text).returns);
  const auto runs_own = run_polyak(eval("--episodes 3 --max-steps 40 --seed " + std::to_string(FakeRun::kSeed)));
  ASSERT_EQ(runs_own.status, 0) << runs_own.text;
  ASSERT_EQ(parse(runs_own.text).returns.size(), 3u);
  for (double r : parse(fresh.text).returns) {
    for (double own : parse(runs_own.text).returns) EXPECT_NE(r, own);
  }
}

TEST_F(EvalCliTest, TheSameSeedTwiceGivesIdenticalReturnsAndAnotherSeedOthers) {
  const auto a = run_polyak(eval("--seed 7 --episodes 2 --max-steps 40"));
  const auto b = run_polyak(eval("--seed 7 --episodes 2 --max-steps 40"));
  const auto c = run_polyak(eval("--seed 8 --episodes 2 --max-steps 40"));
  ASSERT_EQ(a.status, 0) << a.text;
  ASSERT_EQ(c.status, 0) << c.text;
  EXPECT_EQ(parse(a.text).returns, parse(b.text).returns);
  ASSERT_EQ(parse(c.text).returns.size(), 2u);
  EXPECT_NE(parse(c.text).returns, parse(a.text).returns);
}

TEST_F(EvalCliTest, SeedsListRunsEpisodesForEachSeed) {
  const auto out = run_polyak(eval("--seeds 1,2,3 --episodes 2 --max-steps 5"));
  ASSERT_EQ(out.status, 0) << out.text;
  EXPECT_EQ(parse(out.text).episodes, 6) << out.text;
  EXPECT_NE(out.text.find("seed 3 episode 1:"), std::string::npos) << out.text;
  EXPECT_EQ(run_polyak(eval("--seed 1 --seeds 2,3")).status, 2);  // one or the other
}

TEST_F(EvalCliTest, VideoIsALoopingGifOfTheFirstEpisodeEveryKthFrame) {
  const fs::path gif = scratch_.path() / "first.gif";
  const auto out = run_polyak(eval("--episodes 2 --max-steps 30 --video " + gif.string() + " --video-every 4"));
  ASSERT_EQ(out.status, 0) << out.text;
  const auto read = test::GifFile::read(gif.string());
  ASSERT_TRUE(read.ok) << read.error;
  EXPECT_EQ(read.frames.size(), 8u);  // t = 0, 4, ..., 28 of 30 steps: floor(30 / 4) + 1
  EXPECT_EQ(read.width, 500);         // Pendulum-v1's frame
  EXPECT_EQ(read.height, 500);
  EXPECT_TRUE(read.loops_forever);
  int total_cs = 0;
  for (int d : read.delays_cs) total_cs += d;
  EXPECT_EQ(total_cs, 107);  // 8 frames of 4 steps at 30 fps: round(8 * 4 / 30 s)
  bool moved = false;
  for (const auto& frame : read.frames) moved = moved || frame != read.frames[0];
  EXPECT_TRUE(moved) << "every frame is the same";
  EXPECT_NE(out.text.find("8 frames"), std::string::npos) << out.text;
}

TEST_F(EvalCliTest, AMissingRunDirectoryIsAUsageErrorNamingIt) {
  const std::string missing = (scratch_.path() / "no-such-run").string();
  const auto out = run_polyak("eval " + missing);
  EXPECT_EQ(out.status, 2) << out.text;
  EXPECT_NE(out.text.find(missing), std::string::npos) << out.text;
}

TEST_F(EvalCliTest, ARunWithoutConfigOrCheckpointIsAUsageErrorNamingTheFile) {
  fs::remove_all(run_dir() / "checkpoints");
  fs::remove(run_dir() / "checkpoint");
  auto out = run_polyak(eval(""));
  EXPECT_EQ(out.status, 2) << out.text;
  EXPECT_NE(out.text.find((run_dir() / "checkpoint").string()), std::string::npos) << out.text;
  fs::remove(run_dir() / "config.toml");
  out = run_polyak(eval(""));
  EXPECT_EQ(out.status, 2) << out.text;
  EXPECT_NE(out.text.find((run_dir() / "config.toml").string()), std::string::npos) << out.text;
}

TEST_F(EvalCliTest, ACorruptCheckpointFailsWithExitCode1) {
  for (const auto& entry : fs::recursive_directory_iterator(run_dir() / "checkpoints")) {
    if (entry.path().filename() == "state.bin") std::ofstream(entry.path(), std::ios::app) << "garbage";
  }
  const auto out = run_polyak(eval(""));
  EXPECT_EQ(out.status, 1) << out.text;
  EXPECT_NE(out.text.find("checkpoint"), std::string::npos) << out.text;
}

}  // namespace
}  // namespace polyak
