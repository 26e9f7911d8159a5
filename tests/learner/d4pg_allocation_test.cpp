// D4PG's update allocates nothing: target, projection, critic, actor and Polyak averaging,
// at the default sizes, with every heap allocation of the process counted
// (tests/support/allocation_counter.h counts Eigen's malloc too).
#include <gtest/gtest.h>

#include "common/rng.h"
#include "learner/d4pg.h"
#include "tests/support/allocation_counter.h"

namespace polyak::learner {
namespace {

void expect_update_allocates_nothing(const D4pgOptions& o) {
  D4pg d4pg(o);
  replay::Batch b(o.obs_dim, o.action_dim, o.batch_size);
  Rng rng(3);
  for (auto* m : {&b.obs, &b.next_obs, &b.actions}) {
    for (Eigen::Index i = 0; i < m->size(); ++i) m->data()[i] = float(rng.uniform(-1, 1));
  }
  for (Eigen::Index i = 0; i < b.rewards.size(); ++i) b.rewards[i] = float(rng.uniform(-16, 0));
  b.discounts.setConstant(0.98f * 0.98f * 0.98f);
  b.discounts[0] = 0.0f;  // a terminal transition too
  d4pg.update(b);  // warm-up: nothing is allocated lazily, but keep the first call apart
  AllocationCounter counter;
  for (int i = 0; i < 3; ++i) d4pg.update(b);
  EXPECT_EQ(counter.count(), 0);
}

TEST(D4pgAllocationTest, UpdateAtBatch256With400x300And51AtomsAllocatesNothing) {
  D4pgOptions o;
  o.obs_dim = 3;
  o.action_dim = 1;
  expect_update_allocates_nothing(o);  // the defaults: 400-300, batch 256, 51 atoms
}

TEST(D4pgAllocationTest, UpdateWithALargerActionAndOddSizesAllocatesNothing) {
  D4pgOptions o;
  o.obs_dim = 24;
  o.action_dim = 4;
  o.hidden = {64, 64};
  o.batch_size = 100;
  o.atoms = 101;
  o.v_min = -820;
  o.v_max = 0;
  expect_update_allocates_nothing(o);
}

}  // namespace
}  // namespace polyak::learner
