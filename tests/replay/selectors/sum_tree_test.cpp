// The sum tree: totals and prefix search over non-negative leaves, any capacity.
#include "replay/selectors/sum_tree.h"

#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>
#include <vector>

#include "common/rng.h"

namespace polyak::replay {
namespace {

// Capacities around powers of two, where a level has an odd count and a missing child.
constexpr int64_t kCapacities[] = {1, 2, 3, 5, 7, 8, 9, 13, 64, 100, 1000};

// The leaf a brute-force scan gives: the first i with u < prefix(i + 1), skipping zeros.
int64_t brute_force_find(const std::vector<double>& leaves, double u) {
  double prefix = 0;
  for (size_t i = 0; i < leaves.size(); ++i) {
    prefix += leaves[i];
    if (leaves[i] > 0 && u < prefix) return int64_t(i);
  }
  return -1;  // u at or past the total
}

// Small integers (a third of them 0), so every sum is exact and the tree must agree with
// the left-to-right scan to the last bit.
double random_integer_value(Rng& rng) { return rng.below(3) == 0 ? 0.0 : double(rng.below(100)); }

TEST(SumTreeTest, TotalIsTheSumOfTheLeavesAfterRandomUpdates) {
  Rng rng(1);
  for (int64_t n : kCapacities) {
    SumTree tree(n);
    std::vector<double> leaves(n, 0.0);
    EXPECT_EQ(tree.total(), 0.0);  // all leaves start at 0
    for (int update = 0; update < 2000; ++update) {
      const auto leaf = int64_t(rng.below(n));
      leaves[leaf] = rng.below(4) == 0 ? 0.0 : rng.uniform() * 10;  // overwrites, incl. zeros
      tree.set(leaf, leaves[leaf]);
      double sum = 0;
      for (double v : leaves) sum += v;
      ASSERT_NEAR(tree.total(), sum, 1e-12 * sum) << "capacity " << n << ", update " << update;
      ASSERT_EQ(tree.value(leaf), leaves[leaf]);
    }
  }
}

TEST(SumTreeTest, MinPositiveIsTheSmallestNonZeroLeafAfterRandomUpdates) {
  Rng rng(2);
  for (int64_t n : kCapacities) {
    SumTree tree(n);
    std::vector<double> leaves(n, 0.0);
    EXPECT_EQ(tree.min_positive(), std::numeric_limits<double>::infinity());  // none yet
    for (int update = 0; update < 2000; ++update) {
      const auto leaf = int64_t(rng.below(n));
      leaves[leaf] = rng.below(3) == 0 ? 0.0 : rng.uniform() * 10;  // zeros come and go
      tree.set(leaf, leaves[leaf]);
      double least = std::numeric_limits<double>::infinity();
      for (double v : leaves) if (v > 0 && v < least) least = v;
      ASSERT_EQ(tree.min_positive(), least) << "capacity " << n << ", update " << update;
    }
    for (int64_t i = 0; i < n; ++i) tree.set(i, 0.0);
    EXPECT_EQ(tree.min_positive(), std::numeric_limits<double>::infinity());
  }
}

TEST(SumTreeTest, FindReturnsTheLeafWhosePrefixIntervalContainsU) {
  Rng rng(2);
  for (int64_t n : kCapacities) {
    SumTree tree(n);
    std::vector<double> leaves(n, 0.0);
    for (int round = 0; round < 50; ++round) {
      for (int k = 0; k < 1 + n / 4; ++k) {  // a few updates between the searches
        const auto leaf = int64_t(rng.below(n));
        leaves[leaf] = random_integer_value(rng);
        tree.set(leaf, leaves[leaf]);
      }
      if (tree.total() == 0) continue;
      for (int q = 0; q < 100; ++q) {
        const double u = rng.uniform() * tree.total();
        ASSERT_EQ(tree.find(u), brute_force_find(leaves, u)) << "capacity " << n << ", u " << u;
      }
      double prefix = 0;  // and every interval's exact left end, where off-by-ones live
      for (int64_t i = 0; i < n; ++i) {
        if (prefix < tree.total()) {
          ASSERT_EQ(tree.find(prefix), brute_force_find(leaves, prefix));
        }
        prefix += leaves[i];
      }
    }
  }
}

TEST(SumTreeTest, FindNeverReturnsAZeroWeightLeaf) {
  // Zeros first, last, and in runs that span whole subtrees.
  const std::vector<double> leaves = {0, 0, 3, 0, 0, 0, 0, 0, 0, 1, 0, 2, 0};
  SumTree tree(int64_t(leaves.size()));
  for (size_t i = 0; i < leaves.size(); ++i) tree.set(int64_t(i), leaves[i]);
  ASSERT_EQ(tree.total(), 6.0);
  for (double u = 0; u < 6.0; u += 0.125) {
    const int64_t leaf = tree.find(u);
    ASSERT_GT(leaves[leaf], 0.0) << "u " << u << " gave leaf " << leaf;
  }
  EXPECT_EQ(tree.find(0.0), 2);   // [0, 3) is leaf 2's
  EXPECT_EQ(tree.find(3.0), 9);   // [3, 4) is leaf 9's: the zeros between own nothing
  EXPECT_EQ(tree.find(4.0), 11);  // [4, 6) is leaf 11's
  EXPECT_EQ(tree.find(-1.0), 2);  // below 0: the first positive leaf, not leaf 0
  const int64_t nan_leaf = tree.find(std::numeric_limits<double>::quiet_NaN());
  ASSERT_TRUE(nan_leaf >= 0 && nan_leaf < 13);  // NaN: in range
  EXPECT_GT(leaves[nan_leaf], 0.0);             // and positive
}

TEST(SumTreeTest, FindAtOrAboveTheTotalGivesTheLastPositiveLeafNeverOneOutOfRange) {
  // Rounding can make u = uniform() * total() land on the total. Every capacity, so that
  // missing right children sit at every level; with the last leaf positive, then zero.
  for (int64_t n : kCapacities) {
    for (bool last_zero : {false, true}) {
      if (n == 1 && last_zero) continue;
      SumTree tree(n);
      for (int64_t i = 0; i < n; ++i) tree.set(i, 0.1 * double(i + 1));
      if (last_zero) tree.set(n - 1, 0.0);
      const int64_t last = last_zero ? n - 2 : n - 1;
      const double total = tree.total();
      const double inf = std::numeric_limits<double>::infinity();
      SCOPED_TRACE("capacity " + std::to_string(n));
      EXPECT_EQ(tree.find(total), last);                          // exactly the total
      EXPECT_EQ(tree.find(std::nextafter(total, inf)), last);     // one ulp above
      EXPECT_EQ(tree.find(2 * total), last);                      // far above
      EXPECT_EQ(tree.find(inf), last);                            // beyond
      EXPECT_EQ(tree.find(std::nextafter(total, 0.0)), last);     // one ulp below
    }
  }
}

TEST(SumTreeTest, SettingEveryLeafBackToZeroLeavesATotalOfExactlyZero) {
  // Delta accumulation (total += new - old) would leave rounding residue here; recomputing
  // each node from its children cannot.
  Rng rng(3);
  SumTree tree(1000);
  for (int update = 0; update < 100000; ++update) tree.set(int64_t(rng.below(1000)), rng.uniform() * 1e3);
  ASSERT_GT(tree.total(), 0.0);
  for (int64_t i = 0; i < 1000; ++i) tree.set(i, 0.0);
  EXPECT_EQ(tree.total(), 0.0);
}

TEST(SumTreeTest, ASingleLeafIsItsOwnRoot) {
  SumTree tree(1);
  tree.set(0, 2.5);
  EXPECT_EQ(tree.total(), 2.5);
  EXPECT_EQ(tree.find(0.0), 0);
  EXPECT_EQ(tree.find(7.0), 0);
}

TEST(SumTreeTest, HoldsAboutFourDoublesPerLeaf) {
  SumTree tree(1000);
  // 1000 + 500 + 250 + 125 + 63 + 32 + 16 + 8 + 4 + 2 + 1 = 2001 nodes, each a sum and a min
  EXPECT_EQ(tree.memory_bytes(), 2 * 2001 * sizeof(double));
}

TEST(SumTreeTest, RejectsBadCapacityLeavesAndValuesChangingNothing) {
  EXPECT_THROW(SumTree(0), std::invalid_argument);
  SumTree tree(4);
  tree.set(1, 2.0);
  EXPECT_THROW(tree.set(4, 1.0), std::out_of_range);
  EXPECT_THROW(tree.set(-1, 1.0), std::out_of_range);
  EXPECT_THROW(tree.set(1, -1.0), std::invalid_argument);
  EXPECT_THROW(tree.set(1, std::numeric_limits<double>::quiet_NaN()), std::invalid_argument);
  EXPECT_THROW(tree.set(1, std::numeric_limits<double>::infinity()), std::invalid_argument);
  EXPECT_EQ(tree.value(1), 2.0);  // unchanged
  EXPECT_EQ(tree.total(), 2.0);
}

}  // namespace
}  // namespace polyak::replay
