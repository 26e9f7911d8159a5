// DrQ's random shift: every image comes out as its input moved by one offset in
// [-pad, pad]^2 with the border repeated, all channels together; the offsets are uniform over
// the (2 pad + 1)^2 choices and independent per image; pad 0 copies; refusals; no allocation.
#include "learner/random_shift.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <algorithm>
#include <map>
#include <utility>

#include "tests/support/allocation_counter.h"

namespace polyak::learner {
namespace {

using Eigen::MatrixXf;

// The image `image` (h x w x c, channels-last) moved by (dy, dx) with its border repeated.
Eigen::VectorXf shifted(const Eigen::VectorXf& image, const nn::ImageShape& s, int dy, int dx) {
  Eigen::VectorXf out(image.size());
  for (int y = 0; y < s.height; ++y) {
    for (int x = 0; x < s.width; ++x) {
      const int sy = std::clamp(y + dy, 0, s.height - 1), sx = std::clamp(x + dx, 0, s.width - 1);
      for (int ch = 0; ch < s.channels; ++ch) out((y * s.width + x) * s.channels + ch) = image((sy * s.width + sx) * s.channels + ch);
    }
  }
  return out;
}

// The offsets (dy, dx) in [-pad, pad]^2 that turn `in` into `out`.
std::vector<std::pair<int, int>> offsets_between(const Eigen::VectorXf& in, const Eigen::VectorXf& out, const nn::ImageShape& s,
                                                 int pad) {
  std::vector<std::pair<int, int>> found;
  for (int dy = -pad; dy <= pad; ++dy) {
    for (int dx = -pad; dx <= pad; ++dx) {
      if (shifted(in, s, dy, dx) == out) found.emplace_back(dy, dx);
    }
  }
  return found;
}

TEST(RandomShiftTest, EveryImageIsItsInputMovedByOneOffsetWithTheBorderRepeated) {
  const nn::ImageShape s{12, 10, 3};
  constexpr int kPad = 4, kImages = 1600;
  Rng rng(1);
  MatrixXf in = MatrixXf::Random(s.size(), kImages), out(s.size(), kImages);
  random_shift(in, s, kPad, rng, out);
  std::map<std::pair<int, int>, int> counts;
  for (int j = 0; j < kImages; ++j) {
    const auto found = offsets_between(in.col(j), out.col(j), s, kPad);
    ASSERT_EQ(found.size(), 1u) << "image " << j;  // random pixels: one offset explains it
    ++counts[found[0]];
  }
  // Uniform over the 81 offsets: each expected 1600 / 81 = 19.8 times (a Poisson count
  // outside [2, 45] has a chance below 1e-5 per offset).
  EXPECT_EQ(counts.size(), 81u);
  for (const auto& [offset, n] : counts) {
    EXPECT_GE(n, 2) << offset.first << "," << offset.second;
    EXPECT_LE(n, 45) << offset.first << "," << offset.second;
  }
}

TEST(RandomShiftTest, PadZeroCopiesAndBadShapesAreRefused) {
  const nn::ImageShape s{4, 4, 2};
  Rng rng(2);
  const MatrixXf in = MatrixXf::Random(32, 5);
  MatrixXf out(32, 5);
  random_shift(in, s, 0, rng, out);
  EXPECT_EQ(out, in);
  EXPECT_THROW(random_shift(in, s, -1, rng, out), std::invalid_argument);
  MatrixXf wrong(32, 4);
  EXPECT_THROW(random_shift(in, s, 2, rng, wrong), std::invalid_argument);
  EXPECT_THROW(random_shift(in, nn::ImageShape{4, 4, 3}, 2, rng, out), std::invalid_argument);
}

TEST(RandomShiftTest, AllocatesNothing) {
  const nn::ImageShape s{84, 84, 3};
  Rng rng(3);
  const MatrixXf in = MatrixXf::Random(s.size(), 16);
  MatrixXf out(s.size(), 16);
  AllocationCounter counter;
  random_shift(in, s, 4, rng, out);
  EXPECT_EQ(counter.count(), 0);
}

}  // namespace
}  // namespace polyak::learner
