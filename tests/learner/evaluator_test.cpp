// Evaluation off the update thread: the asynchronous evaluator gives exactly what an
// evaluation on the caller's thread gives, hands each result over once, and never makes
// the caller wait unless an evaluation is still running when the next one starts.
#include "learner/evaluator.h"

#include <gtest/gtest.h>

#include <chrono>
#include <thread>
#include <vector>

#include "common/clock.h"
#include "common/denormals.h"
#include "common/rng.h"

namespace polyak::learner {
namespace {

std::vector<float> random_params(int n, uint64_t seed) {
  Rng rng(seed);
  std::vector<float> p(static_cast<size_t>(n));
  for (float& v : p) v = float(rng.uniform(-0.5, 0.5));
  return p;
}

TEST(AsyncEvaluatorTest, GivesWhatAnEvaluationOnTheCallersThreadGives) {
  flush_denormals_to_zero();  // as the learner's update thread, where evaluations used to run
  Evaluator direct("Pendulum-v1", 3, nn::ModelSpec{{16, 16}}, 7);
  AsyncEvaluator async("Pendulum-v1", 3, nn::ModelSpec{{16, 16}}, 7);
  for (uint64_t seed : {1u, 2u}) {
    const auto params = random_params(direct.num_params(), seed);
    const EvalResult expected = direct.run(params);
    EXPECT_FALSE(async.start(params, {100 * seed, 10 * seed, seed}).has_value());
    const auto finished = async.wait();
    ASSERT_TRUE(finished.has_value());
    EXPECT_EQ(finished->result.returns, expected.returns);  // bit for bit
    EXPECT_EQ(finished->point.env_steps, 100 * seed);
    EXPECT_EQ(finished->point.updates, 10 * seed);
    EXPECT_EQ(finished->point.policy_version, seed);
    EXPECT_FALSE(async.poll().has_value());  // handed over once
  }
}

TEST(AsyncEvaluatorTest, StartReturnsAtOnceAndTheResultArrivesByPoll) {
  // 20 BipedalWalker episodes of up to 1600 steps: long enough to be still running when
  // start() returns.
  AsyncEvaluator async("BipedalWalker-v3", 20, nn::ModelSpec{{64, 64}}, 3);
  const Evaluator sizes("BipedalWalker-v3", 1, nn::ModelSpec{{64, 64}}, 3);
  const auto params = random_params(sizes.num_params(), 5);
  const double t0 = now_seconds();
  EXPECT_FALSE(async.start(params, {1, 2, 3}).has_value());
  const double start_s = now_seconds() - t0;
  std::optional<AsyncEvaluator::Finished> finished;
  while (!(finished = async.poll()) && now_seconds() - t0 < 60) std::this_thread::sleep_for(std::chrono::milliseconds(1));
  ASSERT_TRUE(finished.has_value());
  const double eval_s = finished->finished_s - t0;
  EXPECT_LT(start_s, 0.1 * eval_s) << "start " << start_s << " s, evaluation " << eval_s << " s";
  EXPECT_EQ(finished->result.episodes, 20);
}

TEST(AsyncEvaluatorTest, ASecondStartWaitsForTheFirstAndReturnsIt) {
  AsyncEvaluator async("Pendulum-v1", 2, nn::ModelSpec{{8}}, 1);
  const Evaluator sizes("Pendulum-v1", 1, nn::ModelSpec{{8}}, 1);
  const auto params = random_params(sizes.num_params(), 9);
  EXPECT_FALSE(async.start(params, {1, 1, 1}).has_value());
  const auto previous = async.start(params, {2, 2, 2});
  ASSERT_TRUE(previous.has_value());
  EXPECT_EQ(previous->point.env_steps, 1u);
  const auto last = async.wait();
  ASSERT_TRUE(last.has_value());
  EXPECT_EQ(last->point.env_steps, 2u);
  EXPECT_EQ(last->result.returns, previous->result.returns);  // same parameters, same seeds
}

TEST(AsyncEvaluatorTest, AnEvaluationAboveTheBarIsConfirmedOnTheEpisodesThatFollowItsOwn) {
  flush_denormals_to_zero();
  AsyncEvaluator async("Pendulum-v1", 2, nn::ModelSpec{{8}}, 4, PolicyHead::kTanh, /*confirm_episodes=*/3);
  Evaluator all_five("Pendulum-v1", 5, nn::ModelSpec{{8}}, 4);  // episodes 0-4 of the same seed
  const auto params = random_params(all_five.num_params(), 11);
  const EvalResult expected = all_five.run(params);
  ASSERT_FALSE(async.start(params, {1, 1, 1}, /*confirm_above=*/-1e9).has_value());
  const auto confirmed = async.wait();
  ASSERT_TRUE(confirmed && confirmed->confirmed);
  EXPECT_EQ(confirmed->result.episodes, 2);
  EXPECT_EQ(confirmed->confirmed->returns, expected.returns);  // its own 2, then episodes 2-4
  EXPECT_DOUBLE_EQ(confirmed->confirmed->mean, expected.mean);
  // Below the bar (and with no bar given): reported as it is, unconfirmed.
  ASSERT_FALSE(async.start(params, {2, 2, 2}, confirmed->result.mean + 1).has_value());
  const auto below = async.wait();
  ASSERT_TRUE(below);
  EXPECT_FALSE(below->confirmed);
  ASSERT_FALSE(async.start(params, {3, 3, 3}).has_value());
  EXPECT_FALSE(async.wait()->confirmed);
}

TEST(AsyncEvaluatorTest, RefusesParametersOfAnotherNetwork) {
  AsyncEvaluator async("Pendulum-v1", 1, nn::ModelSpec{{8}}, 1);
  EXPECT_THROW(async.start(std::vector<float>(3), {}), std::invalid_argument);
}

}  // namespace
}  // namespace polyak::learner
