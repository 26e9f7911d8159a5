// Proportional prioritized selection (Schaul et al. 2016): draws in proportion to
// max(priority, 1e-6)^exponent, new items at the running max priority.
#include "replay/selectors/prioritized.h"

#include <gtest/gtest.h>

#include <cfloat>
#include <cmath>
#include <limits>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>

#include "common/rng.h"
#include "tests/support/allocation_counter.h"

namespace polyak::replay {
namespace {

constexpr double kNan = std::numeric_limits<double>::quiet_NaN();
constexpr double kInf = std::numeric_limits<double>::infinity();

// The 0.999 quantile of the chi-square distribution with 9 degrees of freedom (10 slots
// minus 1): 27.877 (NIST/SEMATECH e-Handbook of Statistical Methods, table 1.3.6.7.4;
// recomputed here by bisection on the regularized incomplete gamma: 27.87716). A correct
// sampler exceeds it with probability 0.001; the seed is fixed, so the test is repeatable.
constexpr double kChiSquare9Dof999 = 27.877;

// Pearson's statistic: sum over slots of (observed - expected)^2 / expected.
double chi_square(const std::vector<int64_t>& counts, const std::vector<double>& expected_p, int64_t draws) {
  double stat = 0;
  for (size_t i = 0; i < counts.size(); ++i) {
    const double expected = expected_p[i] * double(draws);
    stat += (double(counts[i]) - expected) * (double(counts[i]) - expected) / expected;
  }
  return stat;
}

// Counts of `draws` slots drawn in batches of 256.
std::vector<int64_t> draw_counts(Selector& selector, int64_t size, int64_t draws, uint64_t seed) {
  Rng rng(seed);
  std::vector<int64_t> counts(size, 0), slots(256);
  std::vector<double> probabilities(256);
  for (int64_t done = 0; done < draws; done += 256) {
    selector.sample(rng, 0, size, slots, probabilities);
    for (int64_t s : slots) ++counts.at(s);  // a slot outside [0, size) throws
  }
  return counts;
}

// A selector with slots [0, n) inserted and slot i at priority i + 1.
std::unique_ptr<Selector> with_rising_priorities(int64_t n, double exponent) {
  auto selector = make_prioritized_selector(n, exponent);
  for (int64_t i = 0; i < n; ++i) selector->insert(i);
  for (int64_t i = 0; i < n; ++i) selector->set_priority(i, double(i + 1));
  return selector;
}

std::vector<double> proportional(int64_t n, double exponent) {
  std::vector<double> p(n);
  double sum = 0;
  for (int64_t i = 0; i < n; ++i) sum += p[i] = std::pow(double(i + 1), exponent);
  for (auto& v : p) v /= sum;
  return p;
}

TEST(PrioritizedSelectorTest, IsPrioritized) {
  EXPECT_TRUE(make_prioritized_selector(4, 0.6)->prioritized());
}

TEST(PrioritizedSelectorTest, NewItemsGetPriorityOneBeforeAnyIsSet) {
  auto selector = make_prioritized_selector(4, 0.6);
  EXPECT_EQ(selector->max_priority(), 1.0);  // Schaul et al., Algorithm 1: p_1 = 1
  selector->insert(0);
  EXPECT_EQ(selector->priority(0), 1.0);
  EXPECT_EQ(selector->mass(1), 1.0);  // 1^0.6
}

TEST(PrioritizedSelectorTest, SetPriorityRaisesTheMaxPriorityThatNewItemsGet) {
  auto selector = make_prioritized_selector(4, 0.5);
  selector->insert(0);
  selector->set_priority(0, 9.0);
  EXPECT_EQ(selector->max_priority(), 9.0);
  selector->insert(1);
  EXPECT_EQ(selector->priority(1), 9.0);  // new items start at the running max
  EXPECT_EQ(selector->mass(2), 6.0);      // 9^0.5 + 9^0.5
}

TEST(PrioritizedSelectorTest, ALowerPriorityDoesNotLowerTheMaxPriority) {
  auto selector = make_prioritized_selector(4, 0.5);
  selector->insert(0);
  selector->set_priority(0, 9.0);
  selector->set_priority(0, 0.25);
  EXPECT_EQ(selector->priority(0), 0.25);
  EXPECT_EQ(selector->max_priority(), 9.0);  // the largest ever set, not the largest stored
}

TEST(PrioritizedSelectorTest, AnOverwrittenSlotGetsTheMaxPriorityAgain) {
  auto selector = make_prioritized_selector(2, 1.0);
  selector->insert(0);
  selector->insert(1);
  selector->set_priority(0, 4.0);
  selector->set_priority(0, 0.5);
  selector->insert(0);  // the ring wrapped: slot 0 holds a new transition
  EXPECT_EQ(selector->priority(0), 4.0);
  EXPECT_EQ(selector->mass(2), 5.0);  // 4 + 1
}

TEST(PrioritizedSelectorTest, SetMaxPriorityRestoresTheValueNewItemsGetEvenIfLower) {
  auto selector = make_prioritized_selector(4, 1.0);
  selector->insert(0);
  selector->set_priority(0, 8.0);
  selector->set_max_priority(3.0);  // a snapshot's value
  EXPECT_EQ(selector->max_priority(), 3.0);
  selector->insert(1);
  EXPECT_EQ(selector->priority(1), 3.0);
}

TEST(PrioritizedSelectorTest, RejectsNanInfiniteAndNegativePrioritiesNamingTheValueAndChangesNothing) {
  auto selector = make_prioritized_selector(4, 0.6);
  selector->insert(0);
  selector->insert(1);
  selector->set_priority(1, 2.0);
  const double mass = selector->mass(2);
  for (double bad : {kNan, kInf, -kInf, -0.5}) {
    try {
      selector->set_priority(1, bad);
      ADD_FAILURE() << "accepted priority " << bad;
    } catch (const std::invalid_argument& e) {
      std::ostringstream value;
      value << bad;  // "nan", "inf", "-inf", "-0.5"
      EXPECT_NE(std::string(e.what()).find(value.str()), std::string::npos) << e.what();
    }
    EXPECT_THROW(selector->set_max_priority(bad), std::invalid_argument);
  }
  EXPECT_EQ(selector->priority(1), 2.0);  // unchanged
  EXPECT_EQ(selector->max_priority(), 2.0);
  EXPECT_EQ(selector->mass(2), mass);
}

TEST(PrioritizedSelectorTest, RejectsAPriorityWhoseWeightWouldOverflowTheTotal) {
  auto selector = make_prioritized_selector(4, 2.0);
  selector->insert(0);
  EXPECT_THROW(selector->set_priority(0, 1e200), std::invalid_argument);  // 1e400 is inf
  EXPECT_THROW(selector->set_max_priority(1e200), std::invalid_argument);
  EXPECT_EQ(selector->priority(0), 1.0);
  EXPECT_EQ(selector->max_priority(), 1.0);
  selector->set_priority(0, 1e150);  // 1e300 is below DBL_MAX / 8: accepted
  EXPECT_TRUE(std::isfinite(selector->mass(1)));
}

TEST(PrioritizedSelectorTest, SetPriorityOnASlotNeverInsertedIsOutOfRange) {
  // Giving an empty slot weight would let samples draw it.
  auto selector = make_prioritized_selector(4, 0.6);
  selector->insert(0);
  EXPECT_THROW(selector->set_priority(1, 1.0), std::out_of_range);
  EXPECT_THROW(selector->set_priority(-1, 1.0), std::out_of_range);
  EXPECT_THROW(selector->insert(4), std::out_of_range);
  EXPECT_EQ(selector->mass(1), 1.0);  // slot 1 still weighs nothing
}

TEST(PrioritizedSelectorTest, RejectsNegativeNonFiniteAndUnderflowingExponents) {
  EXPECT_THROW(make_prioritized_selector(4, -0.1), std::invalid_argument);
  EXPECT_THROW(make_prioritized_selector(4, kNan), std::invalid_argument);
  EXPECT_THROW(make_prioritized_selector(4, kInf), std::invalid_argument);
  EXPECT_THROW(make_prioritized_selector(4, 60.0), std::invalid_argument);  // 1e-360 underflows
  EXPECT_THROW(make_prioritized_selector(0, 0.6), std::invalid_argument);
  EXPECT_NO_THROW(make_prioritized_selector(4, 0.0));
  EXPECT_NO_THROW(make_prioritized_selector(4, 50.0));  // 1e-300 is still a normal double
}

TEST(PrioritizedSelectorTest, MinWeightIsTheLeastStoredWeight) {
  auto selector = make_prioritized_selector(8, 0.5);
  for (int64_t i = 0; i < 4; ++i) selector->insert(i);
  EXPECT_DOUBLE_EQ(selector->min_weight(4), 1.0);       // all at max priority 1
  selector->set_priority(2, 0.25);
  EXPECT_DOUBLE_EQ(selector->min_weight(4), 0.5);       // 0.25^0.5
  selector->set_priority(2, 9.0);
  EXPECT_DOUBLE_EQ(selector->min_weight(4), 1.0);
  EXPECT_EQ(make_uniform_selector(8)->min_weight(3), 1.0);
}

TEST(PrioritizedSelectorTest, MassIsTheSumOfTheWeights) {
  auto selector = with_rising_priorities(4, 0.5);
  EXPECT_DOUBLE_EQ(selector->mass(4), 1.0 + std::sqrt(2.0) + std::sqrt(3.0) + 2.0);
}

TEST(PrioritizedSelectorTest, ReportedProbabilityIsWeightOverTotal) {
  auto selector = with_rising_priorities(10, 0.6);
  Rng rng(4);
  std::vector<int64_t> slots(1000);
  std::vector<double> probabilities(1000);
  selector->sample(rng, 0, 10, slots, probabilities);
  for (size_t i = 0; i < slots.size(); ++i) {
    EXPECT_EQ(probabilities[i], std::pow(double(slots[i] + 1), 0.6) / selector->mass(10));
  }
}

TEST(PrioritizedSelectorTest, SamplingFrequenciesMatchPriorities) {
  constexpr int64_t kDraws = 200192;  // 782 batches of 256
  auto selector = with_rising_priorities(10, 0.6);
  const auto counts = draw_counts(*selector, 10, kDraws, 5);
  EXPECT_LT(chi_square(counts, proportional(10, 0.6), kDraws), kChiSquare9Dof999);
}

TEST(PrioritizedSelectorTest, TheChiSquareCheckRejectsTheWrongExponent) {
  // Positive control: the same draws fail against alpha = 1, the usual bug (exponent ignored).
  constexpr int64_t kDraws = 200192;
  auto selector = with_rising_priorities(10, 0.6);
  const auto counts = draw_counts(*selector, 10, kDraws, 5);
  EXPECT_GT(chi_square(counts, proportional(10, 1.0), kDraws), kChiSquare9Dof999);
}

TEST(PrioritizedSelectorTest, ExponentZeroSamplesUniformlyWhateverThePriorities) {
  constexpr int64_t kDraws = 200192;
  auto selector = with_rising_priorities(10, 0.0);
  selector->set_priority(3, 0.0);
  selector->set_priority(7, 1e6);
  EXPECT_EQ(selector->mass(10), 10.0);  // every weight is x^0 = 1
  const auto counts = draw_counts(*selector, 10, kDraws, 6);
  EXPECT_LT(chi_square(counts, std::vector<double>(10, 0.1), kDraws), kChiSquare9Dof999);
}

TEST(PrioritizedSelectorTest, PrioritiesBelowOneMillionthAreFlooredSoTheItemStaysReachable) {
  auto selector = make_prioritized_selector(2, 1.0);
  selector->insert(0);
  selector->insert(1);
  selector->set_priority(0, 0.0);
  selector->set_priority(1, 1e-9);
  EXPECT_EQ(selector->priority(0), 0.0);     // the raw value is kept for snapshots
  EXPECT_EQ(selector->mass(2), 2e-6);        // both weigh the floor, 1e-6
  const auto counts = draw_counts(*selector, 2, 2560, 7);
  EXPECT_GT(counts[0], 1000);                // each about half of 2560
  EXPECT_GT(counts[1], 1000);
}

TEST(PrioritizedSelectorTest, SamplesOnlyTheStoredSlotsBeforeTheRingIsFull) {
  auto selector = make_prioritized_selector(8, 0.6);
  for (int64_t i = 0; i < 3; ++i) selector->insert(i);
  selector->set_priority(2, 5.0);
  const auto counts = draw_counts(*selector, 3, 25600, 8);
  for (int64_t c : counts) EXPECT_GT(c, 0);
  Rng rng(9);
  std::vector<int64_t> slots(4096);
  std::vector<double> probabilities(4096);
  selector->sample(rng, 0, 3, slots, probabilities);
  for (int64_t s : slots) ASSERT_LT(s, 3);
}

TEST(PrioritizedSelectorTest, SampleAllocatesNothing) {
  auto selector = with_rising_priorities(1000, 0.6);
  Rng rng(10);
  std::vector<int64_t> slots(256);
  std::vector<double> probabilities(256);
  AllocationCounter counter;
  selector->sample(rng, 0, 1000, slots, probabilities);
  selector->set_priority(17, 3.0);
  selector->insert(18);
  EXPECT_EQ(counter.count(), 0);
}

TEST(PrioritizedSelectorTest, MemoryIsThePriorityArrayAndTheTree) {
  auto selector = make_prioritized_selector(1000, 0.6);
  EXPECT_EQ(selector->memory_bytes(), (1000 + 2 * 2001) * sizeof(double));  // raw + tree sums and mins
}

}  // namespace
}  // namespace polyak::replay
