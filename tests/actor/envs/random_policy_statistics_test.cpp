// Statistics of a uniform random policy against Gymnasium's own figures.
//
// Reference: Gymnasium 1.4.0 (commit 3f0476a8cc22) with box2d-py 2.3.8 (Box2D 2.3), NumPy
// 1.24.2, measured on this project's machine (README, "Box2D environments"): 100 episodes
// (CarRacing: 50, see its test),
// env.reset(seed=i), env.action_space.seed(1000 + i), actions from action_space.sample().
// Our episodes draw what Gymnasium's draw: reset(seed=i) takes NumPy's default_rng(i) stream
// (common/numpy_random.h) where the environment does, and the actions are
// action_space.sample() after action_space.seed(1000 + i), i.e. default_rng(1000 + i)
// .uniform(low, high) per dimension, cast to float32 (Gymnasium's Box.sample for a bounded
// box). Box2D 2.4 cannot reproduce Box2D 2.3 step for step, so the comparison is still
// statistical: our mean over the 100 episodes must lie within 3 standard errors of the
// difference of the two means.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <string>
#include <vector>

#include "actor/envs/registry.h"
#include "common/numpy_random.h"

namespace polyak {
namespace {

struct Reference {
  const char* env;
  double return_mean, return_std;  // std with ddof = 1
  double length_mean, length_std;
  int episodes = 100;
};

struct Sample {
  double mean = 0, std = 0;
};

Sample summarise(const std::vector<double>& v) {
  Sample s;
  for (double x : v) s.mean += x / double(v.size());
  for (double x : v) s.std += (x - s.mean) * (x - s.mean) / double(v.size() - 1);
  s.std = std::sqrt(s.std);
  return s;
}

void expect_matches(const Reference& ref) {
  SCOPED_TRACE(ref.env);
  auto env = make_env(ref.env);
  const auto& space = env->action_space();
  std::vector<float> obs(size_t(env->observation_space().size())), action(size_t(space.size()));
  std::vector<double> returns, lengths;
  const int episodes = ref.episodes;
  for (int i = 0; i < episodes; ++i) {
    env->reset(uint64_t(i), obs);
    np::Generator actions(uint64_t(1000 + i));
    double ret = 0;
    int n = 0;
    for (;;) {
      for (size_t k = 0; k < action.size(); ++k) action[k] = float(actions.uniform(space.low[k], space.high[k]));
      const auto r = env->step(action, obs);
      ret += r.reward;
      ++n;
      if (r.terminated || r.truncated) break;
    }
    returns.push_back(ret);
    lengths.push_back(n);
  }
  const Sample r = summarise(returns), l = summarise(lengths);
  std::printf("%s: return %.3f ± %.3f (Gymnasium %.3f ± %.3f), length %.2f ± %.2f (Gymnasium %.2f ± %.2f)\n", ref.env,
              r.mean, r.std, ref.return_mean, ref.return_std, l.mean, l.std, ref.length_mean, ref.length_std);
  const double se_return = std::sqrt((r.std * r.std + ref.return_std * ref.return_std) / episodes);
  const double se_length = std::sqrt((l.std * l.std + ref.length_std * ref.length_std) / episodes);
  EXPECT_NEAR(r.mean, ref.return_mean, 3 * se_return) << "our return " << r.mean << " ± " << r.std;
  EXPECT_NEAR(l.mean, ref.length_mean, 3 * se_length) << "our length " << l.mean << " ± " << l.std;
}

TEST(RandomPolicyStatisticsTest, LunarLanderContinuousMatchesGymnasium) {
  expect_matches({"LunarLanderContinuous-v3", -209.578, 136.639, 108.11, 27.19});
}

TEST(RandomPolicyStatisticsTest, BipedalWalkerMatchesGymnasium) {
  expect_matches({"BipedalWalker-v3", -101.619, 13.080, 441.98, 654.30});
}

// Gymnasium 1.4.0 with box2d-py 2.3.8 and NumPy 2.4.6, 50 episodes
// (`build/gymnasium-venv/bin/python tests/actor/envs/gymnasium_random_policy_statistics.py
// CarRacing-v3 50`): every episode runs to the 1000-step limit, a random policy never leaves
// the playfield; the returns (-0.1 a step, 1000/N a new tile) spread from -42.8 to -20.3.
TEST(RandomPolicyStatisticsTest, CarRacingMatchesGymnasium) {
  expect_matches({"CarRacing-v3", -33.702, 5.120, 1000.0, 0.0, 50});
}

TEST(RandomPolicyStatisticsTest, BipedalWalkerHardcoreMatchesGymnasium) {
  expect_matches({"BipedalWalkerHardcore-v3", -110.394, 16.240, 612.13, 846.59});
}

}  // namespace
}  // namespace polyak
