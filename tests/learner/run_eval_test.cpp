// evaluate_run: a run's checkpoint over fresh episodes, seeded as the learner's evaluator
// seeds its own, summarised as eval.csv summarises them.
#include "learner/run_eval.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>

#include "tests/support/fake_run.h"

namespace polyak::learner {
namespace {
namespace fs = std::filesystem;
using ::testing::HasSubstr;
using test::FakeRun;

class RunEvalTest : public ::testing::Test {
 protected:
  RunEvalTest() : scratch_("run-eval") { FakeRun::write(run_dir()); }
  fs::path run_dir() const { return scratch_.path() / "run"; }
  RunEvalOptions options() const {
    RunEvalOptions o;
    o.run_dir = run_dir().string();
    return o;
  }
  test::ScratchDir scratch_;
};

std::vector<double> returns_of(const RunEval& r) {
  std::vector<double> out;
  for (const auto& e : r.episodes) out.push_back(e.summary.episode_return);
  return out;
}

TEST_F(RunEvalTest, DefaultsToFreshEpisodesTheRunsEpisodeCountAndFullEpisodes) {
  const auto r = evaluate_run(options());
  ASSERT_EQ(r.episodes.size(), size_t(FakeRun::kEvalEpisodes));  // eval.episodes of config.toml
  for (int i = 0; i < FakeRun::kEvalEpisodes; ++i) {
    EXPECT_FALSE(r.episodes[size_t(i)].seed.has_value());  // fresh episodes, no seed's
    EXPECT_EQ(r.episodes[size_t(i)].index, i);
    EXPECT_EQ(r.episodes[size_t(i)].summary.steps, 200);  // Pendulum-v1's time limit
    EXPECT_TRUE(r.episodes[size_t(i)].summary.truncated);
  }
  EXPECT_EQ(r.env_id, "Pendulum-v1");
  EXPECT_THAT(r.checkpoint, HasSubstr("checkpoints"));
}

TEST_F(RunEvalTest, SummaryIsTheMeanAndPopulationStdOfTheReturnedEpisodes) {
  auto o = options();
  o.episodes = 4;
  o.max_steps = 30;
  const auto r = evaluate_run(o);
  const auto returns = returns_of(r);
  ASSERT_EQ(returns.size(), 4u);
  double mean = 0;
  for (double x : returns) mean += x / 4;
  double squares = 0;
  for (double x : returns) squares += (x - mean) * (x - mean);
  EXPECT_EQ(r.returns.episodes, 4);
  EXPECT_DOUBLE_EQ(r.returns.mean, mean);
  EXPECT_DOUBLE_EQ(r.returns.std, std::sqrt(squares / 4));  // population: / n
  EXPECT_GT(r.returns.std, 0);                              // not four identical episodes
  for (const auto& e : r.episodes) EXPECT_EQ(e.summary.steps, 30);
}

TEST_F(RunEvalTest, TheSameSeedGivesIdenticalReturnsAndAnotherSeedOthers) {
  auto o = options();
  o.episodes = 2;
  o.max_steps = 50;
  o.seeds = {11};
  const auto first = returns_of(evaluate_run(o));
  const auto again = returns_of(evaluate_run(o));
  EXPECT_EQ(first, again);  // bit for bit
  o.seeds = {12};
  const auto other = returns_of(evaluate_run(o));
  EXPECT_NE(other[0], first[0]);
  EXPECT_NE(other[1], first[1]);
}

TEST_F(RunEvalTest, SeveralSeedsRunTheirEpisodesSeedBySeed) {
  auto o = options();
  o.episodes = 2;
  o.max_steps = 20;
  o.seeds = {3, 4};
  const auto both = evaluate_run(o);
  ASSERT_EQ(both.episodes.size(), 4u);
  EXPECT_EQ(both.returns.episodes, 4);
  o.seeds = {4};
  const auto alone = evaluate_run(o);
  EXPECT_EQ(both.episodes[2].seed, 4u);
  EXPECT_EQ(both.episodes[2].index, 0);
  EXPECT_EQ(both.episodes[2].summary.episode_return, alone.episodes[0].summary.episode_return);
  EXPECT_EQ(both.episodes[3].summary.episode_return, alone.episodes[1].summary.episode_return);
}

TEST_F(RunEvalTest, WithTheRunsSeedStartsFromTheLearnerEvaluatorsStates) {
  // The learner's evaluator, on the same actor and run seed, sees the same episodes (up to
  // the rounding of its batched forward pass).
  auto o = options();
  o.seeds = {FakeRun::kSeed};
  const auto r = evaluate_run(o);
  auto policy = load_policy(r.checkpoint);
  Evaluator evaluator("Pendulum-v1", FakeRun::kEvalEpisodes, nn::ModelSpec{{16, 16}}, FakeRun::kSeed);
  const auto learner = evaluator.run(policy->network().params());
  ASSERT_EQ(learner.returns.size(), r.episodes.size());
  for (size_t e = 0; e < r.episodes.size(); ++e) {
    EXPECT_NEAR(r.episodes[e].summary.episode_return, learner.returns[e], 1e-3 * std::abs(learner.returns[e])) << e;
  }
  // Without a seed, none of the fresh episodes is one of them.
  const auto fresh = evaluate_run(options());
  for (const auto& e : fresh.episodes) {
    for (double learner_return : learner.returns) EXPECT_NE(e.summary.episode_return, learner_return);
  }
}

TEST_F(RunEvalTest, AMissingRunConfigOrCheckpointIsNamed) {
  auto o = options();
  o.run_dir = (scratch_.path() / "nowhere").string();
  try {
    evaluate_run(o);
    FAIL() << "evaluated a missing run";
  } catch (const std::invalid_argument& e) {
    EXPECT_THAT(e.what(), HasSubstr(o.run_dir));
  }
  fs::remove(run_dir() / "config.toml");
  try {
    evaluate_run(options());
    FAIL() << "evaluated a run without config.toml";
  } catch (const std::invalid_argument& e) {
    EXPECT_THAT(e.what(), HasSubstr("config.toml"));
  }
  FakeRun::write(run_dir());
  fs::remove_all(run_dir() / "checkpoints");
  fs::remove(run_dir() / "checkpoint");
  try {
    evaluate_run(options());
    FAIL() << "evaluated a run without checkpoint";
  } catch (const std::invalid_argument& e) {
    EXPECT_THAT(e.what(), HasSubstr((run_dir() / "checkpoint").string()));
  }
}

TEST_F(RunEvalTest, ACorruptCheckpointIsAFailureNotAUsageError) {
  for (const auto& entry : fs::recursive_directory_iterator(run_dir() / "checkpoints")) {
    if (entry.path().filename() == "state.bin") std::ofstream(entry.path(), std::ios::app) << "garbage";
  }
  EXPECT_THROW(evaluate_run(options()), std::runtime_error);
  try {
    evaluate_run(options());
  } catch (const std::invalid_argument&) {
    FAIL() << "a corrupt checkpoint reported as a missing one";
  } catch (const std::runtime_error&) {
  }
}

}  // namespace
}  // namespace polyak::learner
