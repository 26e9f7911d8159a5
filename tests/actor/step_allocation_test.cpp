// The hot paths of the actor allocate nothing: every heap allocation of this test
// executable is counted (tests/support/allocation_counter.h, which also sees Eigen's malloc).
#include <gtest/gtest.h>

#include <array>

#include "actor/envs/mountain_car_continuous.h"
#include "actor/envs/pendulum.h"
#include "common/network_policy.h"
#include "actor/noise.h"
#include "actor/rollout_policies.h"
#include "tests/support/allocation_counter.h"

namespace polyak {
namespace {

// Number of allocations made by `f`.
template <typename F>
long allocations_of(F&& f) {
  AllocationCounter counter;
  f();
  return counter.count();
}

TEST(StepAllocationTest, CounterSeesAllocations) {
  EXPECT_GE(allocations_of([] { ::operator delete(::operator new(16)); }), 1);
}

TEST(StepAllocationTest, PolicyInferenceAllocatesNothing) {
  Pendulum env;
  NetworkPolicy policy(3, {400, 300}, env.action_space());
  Rng rng(4);
  policy.network().init(rng, 3e-3);
  std::array<float, 3> obs{};
  std::array<float, 1> action{};
  env.reset(2, obs);
  policy.act(obs, action);  // warm-up
  EXPECT_EQ(allocations_of([&] {
              for (int t = 0; t < 200; ++t) {
                policy.act(obs, action);
                env.step(action, obs);
              }
            }),
            0);
}

TEST(StepAllocationTest, PendulumStepAllocatesNothing) {
  Pendulum env;
  std::array<float, 3> obs{};
  env.reset(1, obs);
  const std::array<float, 1> action{1.5f};
  EXPECT_EQ(allocations_of([&] {
              for (int t = 0; t < 1000; ++t) env.step(action, obs);
            }),
            0);
}

TEST(StepAllocationTest, MountainCarStepAllocatesNothing) {
  MountainCarContinuous env;
  std::array<float, 2> obs{};
  env.reset(1, obs);
  const std::array<float, 1> action{0.5f};
  EXPECT_EQ(allocations_of([&] {
              for (int t = 0; t < 1000; ++t) env.step(action, obs);
            }),
            0);
}

TEST(StepAllocationTest, NoiseSamplesAllocateNothing) {
  GaussianNoise gaussian(6, 0.1, Rng(1));
  OrnsteinUhlenbeckNoise ou(6, {}, Rng(2));
  std::array<float, 6> x{};
  EXPECT_EQ(allocations_of([&] {
              for (int t = 0; t < 1000; ++t) {
                gaussian.sample(x);
                ou.sample(x);
              }
              ou.reset();
            }),
            0);
}

TEST(StepAllocationTest, CommandPolicyActAllocatesNothing) {
  CommandPolicy policy("while read -r line; do [ \"$line\" = reset ] || echo 0.25,-1; done", 3, 2);
  policy.begin_episode();
  const std::array<float, 3> obs{0.123456789f, -7.5e-8f, 3.0f};
  std::array<float, 2> action{};
  policy.act(obs, action);  // warm-up
  EXPECT_EQ(allocations_of([&] {
              for (int t = 0; t < 200; ++t) policy.act(obs, action);
            }),
            0);
  EXPECT_EQ(action, (std::array<float, 2>{0.25f, -1.0f}));
}

}  // namespace
}  // namespace polyak
