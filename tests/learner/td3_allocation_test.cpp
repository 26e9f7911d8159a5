// The learner's hot loop allocates nothing: a whole TD3 or DDPG update (target, critics,
// delayed actor, Polyak averaging) at the default sizes, with every heap allocation of the
// process counted (tests/support/allocation_counter.h counts Eigen's malloc too).
#include <gtest/gtest.h>

#include "common/rng.h"
#include "learner/td3.h"
#include "tests/support/allocation_counter.h"

namespace polyak::learner {
namespace {

void expect_update_allocates_nothing(Td3Options o) {
  Td3 td3(o);
  replay::Batch b(o.obs_dim, o.action_dim, o.batch_size);
  Rng rng(3);
  for (auto* m : {&b.obs, &b.next_obs, &b.actions}) {
    for (Eigen::Index i = 0; i < m->size(); ++i) m->data()[i] = float(rng.uniform(-1, 1));
  }
  b.rewards.setConstant(-1.0f);
  b.discounts.setConstant(0.98f);
  td3.update(b);  // warm-up: nothing is allocated lazily, but keep the first call apart
  AllocationCounter counter;
  for (int i = 0; i < 4; ++i) td3.update(b);  // covers both delayed and non-delayed steps
  EXPECT_EQ(counter.count(), 0);
}

TEST(Td3AllocationTest, Td3UpdateAtBatch256With400x300AllocatesNothing) {
  Td3Options o;
  o.obs_dim = 3;
  o.action_dim = 1;
  o.hidden = {400, 300};
  o.batch_size = 256;
  expect_update_allocates_nothing(o);
}

TEST(Td3AllocationTest, DdpgUpdateAllocatesNothing) {
  Td3Options o;
  o.obs_dim = 24;
  o.action_dim = 4;
  o.hidden = {256, 256};
  o.batch_size = 100;
  expect_update_allocates_nothing(ddpg_options(o));
}

TEST(Td3AllocationTest, TheCounterSeesAnAllocation) {
  AllocationCounter counter;
  Eigen::MatrixXf m(64, 64);  // positive control: Eigen's malloc is counted
  m.setZero();
  EXPECT_GT(counter.count(), 0);
}

}  // namespace
}  // namespace polyak::learner
