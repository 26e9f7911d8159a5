// Test helper: a replay batch of uniform random transitions for the learner's tests.
#pragma once

#include <cstdint>

#include "common/rng.h"
#include "learner/td3.h"

namespace polyak::learner {

// Observations and actions in [-1, 1], rewards in [-2, 2], discount 0.99; seeded.
inline replay::Batch random_batch(int obs_dim, int action_dim, int batch_size, uint64_t seed) {
  replay::Batch b(obs_dim, action_dim, batch_size);
  Rng rng(seed);
  for (Eigen::Index i = 0; i < b.obs.size(); ++i) b.obs.data()[i] = float(rng.uniform(-1, 1));
  for (Eigen::Index i = 0; i < b.next_obs.size(); ++i) b.next_obs.data()[i] = float(rng.uniform(-1, 1));
  for (Eigen::Index i = 0; i < b.actions.size(); ++i) b.actions.data()[i] = float(rng.uniform(-1, 1));
  for (Eigen::Index i = 0; i < b.rewards.size(); ++i) b.rewards[i] = float(rng.uniform(-2, 2));
  b.discounts.setConstant(0.99f);
  return b;
}

inline replay::Batch random_batch(const Td3Options& o, uint64_t seed) {
  return random_batch(o.obs_dim, o.action_dim, o.batch_size, seed);
}

}  // namespace polyak::learner
