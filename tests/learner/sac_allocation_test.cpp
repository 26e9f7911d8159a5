// The learner's hot loop allocates nothing with SAC either: a whole update (target with
// fresh policy samples, twin critics, actor, temperature, Polyak averaging) at the default
// sizes, with every heap allocation of the process counted.
#include <gtest/gtest.h>

#include "common/rng.h"
#include "learner/sac.h"
#include "tests/support/allocation_counter.h"

namespace polyak::learner {
namespace {

void expect_update_allocates_nothing(const SacOptions& o) {
  Sac sac(o);
  replay::Batch b(o.obs_dim, o.action_dim, o.batch_size);
  Rng rng(3);
  for (auto* m : {&b.obs, &b.next_obs, &b.actions}) {
    for (Eigen::Index i = 0; i < m->size(); ++i) m->data()[i] = float(rng.uniform(-1, 1));
  }
  b.rewards.setConstant(-1.0f);
  b.discounts.setConstant(0.98f);
  sac.update(b);  // warm-up: nothing is allocated lazily, but keep the first call apart
  AllocationCounter counter;
  for (int i = 0; i < 4; ++i) sac.update(b);  // with policy_delay 2: delayed and non-delayed steps
  EXPECT_EQ(counter.count(), 0);
}

TEST(SacAllocationTest, SacUpdateAtBatch256With256x256AllocatesNothing) {
  SacOptions o;
  o.obs_dim = 3;
  o.action_dim = 1;
  o.hidden = {256, 256};
  o.batch_size = 256;
  expect_update_allocates_nothing(o);
}

TEST(SacAllocationTest, DelayedSacUpdateWithAFixedTemperatureAllocatesNothing) {
  SacOptions o;
  o.obs_dim = 24;
  o.action_dim = 4;
  o.hidden = {64, 64};
  o.batch_size = 100;
  o.policy_delay = 2;
  o.learn_temperature = false;
  expect_update_allocates_nothing(o);
}

}  // namespace
}  // namespace polyak::learner
