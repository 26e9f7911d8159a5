// Uniform selection: every stored slot equally likely; priorities validated and ignored.
#include "replay/selectors/uniform.h"

#include <gtest/gtest.h>

#include <limits>
#include <stdexcept>
#include <vector>

#include "common/rng.h"
#include "tests/support/allocation_counter.h"

namespace polyak::replay {
namespace {

// The 0.999 quantile of the chi-square distribution with 9 degrees of freedom (10 slots
// minus 1): 27.877 (NIST/SEMATECH e-Handbook of Statistical Methods, table 1.3.6.7.4).
constexpr double kChiSquare9Dof999 = 27.877;

std::unique_ptr<Selector> filled_uniform(int64_t capacity, int64_t inserts) {
  auto selector = make_uniform_selector(capacity);
  for (int64_t i = 0; i < inserts; ++i) selector->insert(i % capacity);
  return selector;
}

TEST(UniformSelectorTest, ReportsProbabilityOneOverSize) {
  auto selector = filled_uniform(8, 5);
  Rng rng(1);
  std::vector<int64_t> slots(64);
  std::vector<double> probabilities(64);
  selector->sample(rng, 0, 5, slots, probabilities);
  for (double p : probabilities) EXPECT_EQ(p, 1.0 / 5);
}

TEST(UniformSelectorTest, SamplingFrequenciesAreUniform) {
  constexpr int64_t kDraws = 200000;
  auto selector = filled_uniform(10, 10);
  Rng rng(2);
  std::vector<int64_t> slots(kDraws), counts(10, 0);
  std::vector<double> probabilities(kDraws);
  selector->sample(rng, 0, 10, slots, probabilities);
  for (int64_t s : slots) ++counts.at(s);
  double chi_square = 0;  // Pearson: sum of (observed - expected)^2 / expected
  for (int64_t c : counts) chi_square += (double(c) - 20000.0) * (double(c) - 20000.0) / 20000.0;
  EXPECT_LT(chi_square, kChiSquare9Dof999);
}

TEST(UniformSelectorTest, DrawsOneRngBelowSizePerSlot) {
  // The same slots Table's uniform sampling drew before selectors: seeded runs replay.
  auto selector = filled_uniform(16, 40);
  Rng rng(3), expected(3);
  std::vector<int64_t> slots(100);
  std::vector<double> probabilities(100);
  selector->sample(rng, 0, 16, slots, probabilities);
  for (int64_t s : slots) EXPECT_EQ(s, int64_t(expected.below(16)));
}

TEST(UniformSelectorTest, MassIsSize) {
  auto selector = filled_uniform(8, 3);
  EXPECT_EQ(selector->mass(3), 3.0);
  EXPECT_EQ(selector->mass(8), 8.0);
}

TEST(UniformSelectorTest, SamplesOnlyTheStoredSlotsBeforeTheRingIsFull) {
  auto selector = filled_uniform(8, 3);
  Rng rng(4);
  std::vector<int64_t> slots(4096);
  std::vector<double> probabilities(4096);
  selector->sample(rng, 0, 3, slots, probabilities);
  std::vector<int64_t> counts(3, 0);
  for (int64_t s : slots) ++counts.at(s);  // a slot outside [0, 3) throws
  for (int64_t c : counts) EXPECT_GT(c, 0);
}

TEST(UniformSelectorTest, IsNotPrioritizedAndEveryPriorityIsOne) {
  auto selector = filled_uniform(4, 4);
  EXPECT_FALSE(selector->prioritized());
  EXPECT_EQ(selector->priority(2), 1.0);
  EXPECT_EQ(selector->max_priority(), 1.0);
  EXPECT_EQ(selector->memory_bytes(), 0u);  // nothing kept per slot
}

TEST(UniformSelectorTest, SetPriorityValidatesAndIgnores) {
  auto selector = filled_uniform(4, 2);
  selector->set_priority(1, 7.0);
  selector->set_max_priority(9.0);
  EXPECT_EQ(selector->priority(1), 1.0);  // ignored
  EXPECT_EQ(selector->max_priority(), 1.0);
  EXPECT_EQ(selector->mass(2), 2.0);
  constexpr double kNan = std::numeric_limits<double>::quiet_NaN();
  constexpr double kInf = std::numeric_limits<double>::infinity();
  for (double bad : {kNan, kInf, -1.0}) {
    EXPECT_THROW(selector->set_priority(1, bad), std::invalid_argument);
    EXPECT_THROW(selector->set_max_priority(bad), std::invalid_argument);
  }
  EXPECT_THROW(selector->set_priority(2, 1.0), std::out_of_range);  // slot 2 never written
}

TEST(UniformSelectorTest, RejectsCapacityBelowOneAndSlotsOutsideIt) {
  EXPECT_THROW(make_uniform_selector(0), std::invalid_argument);
  auto selector = make_uniform_selector(4);
  EXPECT_THROW(selector->insert(4), std::out_of_range);
  EXPECT_THROW(selector->insert(-1), std::out_of_range);
}

TEST(UniformSelectorTest, SampleAllocatesNothing) {
  auto selector = filled_uniform(1000, 1000);
  Rng rng(5);
  std::vector<int64_t> slots(256);
  std::vector<double> probabilities(256);
  AllocationCounter counter;
  selector->sample(rng, 0, 1000, slots, probabilities);
  selector->set_priority(3, 2.0);
  EXPECT_EQ(counter.count(), 0);
}

}  // namespace
}  // namespace polyak::replay
