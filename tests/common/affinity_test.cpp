// CPU placement: inside the allowed set, the learner on a core no other learner holds,
// explicit lists checked against the set.
#include "common/affinity.h"

#include <gtest/gtest.h>
#include <sched.h>

#include <algorithm>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

#include "tests/support/files.h"

namespace polyak {
namespace {

bool contains(const std::vector<int>& cpus, int cpu) { return std::find(cpus.begin(), cpus.end(), cpu) != cpus.end(); }

TEST(AffinityTest, TheAllowedSetIsWhatTheKernelSays) {
  cpu_set_t set;
  ASSERT_EQ(sched_getaffinity(0, sizeof set, &set), 0);
  const auto cpus = allowed_cpus();
  EXPECT_EQ(int(cpus.size()), CPU_COUNT(&set));
  for (int c : cpus) EXPECT_TRUE(CPU_ISSET(c, &set)) << c;
  EXPECT_TRUE(std::is_sorted(cpus.begin(), cpus.end()));
}

TEST(AffinityTest, CpuListsParseAndFormatLikeTheKernels) {
  EXPECT_EQ(parse_cpu_list("2,3"), (std::vector<int>{2, 3}));
  EXPECT_EQ(parse_cpu_list("0-3"), (std::vector<int>{0, 1, 2, 3}));
  EXPECT_EQ(parse_cpu_list("5,0-1,1"), (std::vector<int>{0, 1, 5}));  // sorted, no repeats
  EXPECT_EQ(format_cpu_list({0, 1, 2, 5, 7, 8}), "0-2,5,7-8");
  for (const char* bad : {"", "a", "1-", "3-1", "1,,2", "-1", "99999"}) {
    EXPECT_THROW(parse_cpu_list(bad), std::invalid_argument) << bad;
  }
}

TEST(AffinityTest, AnExplicitListOutsideTheAllowedSetIsRefusedNamingTheSet) {
  EXPECT_EQ(restrict_cpus("1", {0, 1}), (std::vector<int>{1}));
  try {
    restrict_cpus("1-2", {0, 1});
    FAIL() << "CPU 2 was accepted";
  } catch (const std::invalid_argument& e) {
    EXPECT_EQ(std::string(e.what()), "CPU 2 is not one this process may run on (0-1)");
  }
}

TEST(AffinityTest, TheLearnerGetsTheLowestFreeCpuOfTheSetAndTheOthersTheRest) {
  TempDir locks;
  const auto p = place_cpus({2, 3, 5}, false, locks.path().string());
  EXPECT_EQ(p.learner, 2);
  ASSERT_TRUE(p.learner_lock);
  EXPECT_EQ(p.learner_lock->cpu(), 2);
  EXPECT_EQ(p.others, (std::vector<int>{3, 5}));
  const auto shared = place_cpus({2, 3, 5}, true, locks.path().string());
  EXPECT_EQ(shared.learner, 3);  // 2 is held by p
  EXPECT_EQ(shared.others, (std::vector<int>{2, 3, 5}));  // share_learner_cpu: all of them
}

TEST(AffinityTest, ACpuHeldByAnotherLearnerIsAvoided) {
  TempDir locks;
  const auto other = CpuLock::try_lock(0, locks.path().string());  // another run's learner
  ASSERT_TRUE(other);
  EXPECT_FALSE(CpuLock::try_lock(0, locks.path().string()));  // taken
  const auto p = place_cpus({0, 1}, false, locks.path().string());
  EXPECT_EQ(p.learner, 1);
  EXPECT_EQ(p.others, (std::vector<int>{0}));
}

TEST(AffinityTest, WhenEveryCpuIsHeldTheLearnerSharesTheLowestAndNothingFails) {
  TempDir locks;
  const auto a = CpuLock::try_lock(0, locks.path().string());
  const auto b = CpuLock::try_lock(1, locks.path().string());
  ASSERT_TRUE(a && b);
  const auto p = place_cpus({0, 1}, false, locks.path().string());
  EXPECT_EQ(p.learner, 0);
  EXPECT_FALSE(p.learner_lock);
  EXPECT_EQ(p.others, (std::vector<int>{1}));
}

TEST(AffinityTest, ALockIsFreeAgainOnceItsHolderIsGone) {
  TempDir locks;
  { const auto held = CpuLock::try_lock(4, locks.path().string()); }
  EXPECT_TRUE(CpuLock::try_lock(4, locks.path().string()));
}

TEST(AffinityTest, WithOneCpuEverythingSharesItAndNothingIsPinnedExclusively) {
  TempDir locks;
  const auto p = place_cpus({1}, false, locks.path().string());
  EXPECT_EQ(p.learner, -1);
  EXPECT_FALSE(p.learner_lock);
  EXPECT_EQ(p.others, (std::vector<int>{1}));
}

TEST(AffinityTest, APinNeverLeavesTheThreadsAllowedSet) {
  const auto allowed = allowed_cpus();
  std::thread([&] {
    ASSERT_TRUE(pin_to_cpus({allowed.front()}));
    EXPECT_EQ(allowed_cpus(), (std::vector<int>{allowed.front()}));
    if (allowed.size() > 1) {
      EXPECT_FALSE(pin_to_cpus({allowed.back()}));  // outside its set now
    }
    EXPECT_TRUE(pin_to_cpus({allowed.front(), allowed.back()}));          // the rest is dropped
    EXPECT_EQ(allowed_cpus(), (std::vector<int>{allowed.front()}));
  }).join();
  EXPECT_TRUE(contains(allowed_cpus(), allowed.back()));  // this thread kept its set
}

}  // namespace
}  // namespace polyak
