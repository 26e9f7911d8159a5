// The image bandit of the convolutional learning tests (tests/learner/td3_test.cpp,
// shared_encoder_test.cpp): an 8 x 8 frame, dark but for one bright column x, whose best
// action is a*(x) = 0.8 (x - 3.5) / 3.5, the reward -(a - a*(x))^2, every transition terminal.
#pragma once

#include <algorithm>

#include "common/rng.h"
#include "replay/transition.h"

namespace polyak::test {

constexpr int kBanditPixels = 64;

inline void bandit_frame(int x, float* image) {
  std::fill_n(image, kBanditPixels, 0.0f);
  for (int y = 0; y < 8; ++y) image[y * 8 + x] = 255.0f;
}

inline float bandit_best(int x) { return 0.8f * (float(x) - 3.5f) / 3.5f; }

// Every column of `b` (64 x B observations, 1 x B actions) a random column x and a uniform
// action with its reward.
inline void fill_bandit_batch(replay::Batch& b, Rng& rng) {
  for (Eigen::Index j = 0; j < b.obs.cols(); ++j) {
    const int x = int(rng.below(8));
    const float a = float(rng.uniform(-1, 1));
    bandit_frame(x, b.obs.col(j).data());
    b.next_obs.col(j) = b.obs.col(j);
    b.actions(0, j) = a;
    b.rewards[j] = -(a - bandit_best(x)) * (a - bandit_best(x));
    b.discounts[j] = 0.0f;
  }
}

}  // namespace polyak::test
