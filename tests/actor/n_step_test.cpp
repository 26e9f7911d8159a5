#include "actor/n_step.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <span>
#include <stdexcept>
#include <string>
#include <vector>

#include "common/rng.h"
#include "tests/support/allocation_counter.h"

namespace polyak {
namespace {

// An emitted transition, copied out of the views (which live only during emit).
struct Emitted {
  std::vector<float> obs;
  std::vector<float> action;
  float reward;
  float discount;
  std::vector<float> next_obs;
  bool terminated;
  bool truncated;
};

struct Collector {
  std::vector<Emitted> out;
  void operator()(const replay::TransitionView& t) {
    out.push_back({{t.observation.begin(), t.observation.end()},
                   {t.action.begin(), t.action.end()},
                   t.reward,
                   t.discount,
                   {t.next_observation.begin(), t.next_observation.end()},
                   t.terminated,
                   t.truncated});
  }
};

// Hand-made episodes have obs_dim = action_dim = 1, s_t = {t} and a_t = {10 + t}, and use
// gamma = 0.5 so that every expected value is exact in binary.
constexpr double kGamma = 0.5;

// Adds step t of a hand-made episode: s_t -> a_t = 10 + t, reward, s_{t+1}.
void add_step(NStepAccumulator& acc, int t, double reward, bool terminated, bool truncated,
              Collector& sink, float offset = 0.0f) {
  const std::array<float, 1> obs{offset + float(t)};
  const std::array<float, 1> action{offset + 10.0f + float(t)};
  const std::array<float, 1> next_obs{offset + float(t + 1)};
  acc.add(obs, action, reward, next_obs, terminated, truncated, sink);
}

TEST(NStepAccumulatorTest, OneStepPassesEveryStepThroughUnchanged) {
  const double gamma = 0.99;  // not exact in binary: the discount must be float(0.99)
  NStepAccumulator acc(1, gamma, 2, 1);
  Collector sink;
  const std::array<float, 2> s0{0.1f, 0.2f}, s1{0.3f, 0.4f}, s2{0.5f, 0.6f};
  const std::array<float, 1> a0{-0.7f}, a1{0.8f};
  const double r0 = 0.1234567891, r1 = -3.3;
  acc.add(s0, a0, r0, s1, false, false, sink);
  EXPECT_EQ(acc.pending(), 0);  // emitted at once
  acc.add(s1, a1, r1, s2, true, false, sink);
  ASSERT_EQ(sink.out.size(), 2u);
  const Emitted& e0 = sink.out[0];
  EXPECT_EQ(e0.obs, std::vector<float>(s0.begin(), s0.end()));
  EXPECT_EQ(e0.action, std::vector<float>(a0.begin(), a0.end()));
  EXPECT_EQ(e0.reward, float(r0));      // r, rounded once
  EXPECT_EQ(e0.discount, float(gamma));  // gamma^1
  EXPECT_EQ(e0.next_obs, std::vector<float>(s1.begin(), s1.end()));
  EXPECT_FALSE(e0.terminated);
  EXPECT_FALSE(e0.truncated);
  const Emitted& e1 = sink.out[1];
  EXPECT_EQ(e1.obs, std::vector<float>(s1.begin(), s1.end()));
  EXPECT_EQ(e1.action, std::vector<float>(a1.begin(), a1.end()));
  EXPECT_EQ(e1.reward, float(r1));
  EXPECT_EQ(e1.discount, 0.0f);  // terminal: no bootstrap
  EXPECT_EQ(e1.next_obs, std::vector<float>(s2.begin(), s2.end()));
  EXPECT_TRUE(e1.terminated);
  EXPECT_FALSE(e1.truncated);

  // A truncated step: discount stays gamma, flag passed through.
  acc.add(s0, a0, r0, s1, false, true, sink);
  ASSERT_EQ(sink.out.size(), 3u);
  EXPECT_EQ(sink.out[2].discount, float(gamma));
  EXPECT_FALSE(sink.out[2].terminated);
  EXPECT_TRUE(sink.out[2].truncated);
}

TEST(NStepAccumulatorTest, MidEpisodeTransitionsSumNDiscountedRewardsAndBootstrapNStepsAhead) {
  NStepAccumulator acc(3, kGamma, 1, 1);
  Collector sink;
  const double rewards[] = {1, 2, 3, 4, 5, 6};
  add_step(acc, 0, rewards[0], false, false, sink);
  add_step(acc, 1, rewards[1], false, false, sink);
  EXPECT_TRUE(sink.out.empty());  // fewer than 3 steps: nothing complete
  EXPECT_EQ(acc.pending(), 2);
  for (int t = 2; t < 6; ++t) add_step(acc, t, rewards[t], false, false, sink);
  ASSERT_EQ(sink.out.size(), 4u);  // t = 0..3 complete; t = 4, 5 pending
  EXPECT_EQ(acc.pending(), 2);
  const float expected_reward[] = {
      2.75f,  // t = 0: 1 + 0.5 * 2 + 0.25 * 3
      4.5f,   // t = 1: 2 + 0.5 * 3 + 0.25 * 4
      6.25f,  // t = 2: 3 + 0.5 * 4 + 0.25 * 5
      8.0f,   // t = 3: 4 + 0.5 * 5 + 0.25 * 6
  };
  for (int t = 0; t < 4; ++t) {
    const Emitted& e = sink.out[t];
    EXPECT_EQ(e.obs, std::vector<float>{float(t)}) << t;           // s_t
    EXPECT_EQ(e.action, std::vector<float>{10.0f + t}) << t;       // a_t
    EXPECT_EQ(e.reward, expected_reward[t]) << t;
    EXPECT_EQ(e.discount, 0.125f) << t;                            // 0.5^3
    EXPECT_EQ(e.next_obs, std::vector<float>{float(t + 3)}) << t;  // s_{t+3}
    EXPECT_FALSE(e.terminated) << t;
    EXPECT_FALSE(e.truncated) << t;
  }
}

TEST(NStepAccumulatorTest, TerminationFlushesTheTailWithDiscountZero) {
  NStepAccumulator acc(3, kGamma, 1, 1);
  Collector sink;
  for (int t = 0; t < 4; ++t) add_step(acc, t, t + 1, false, false, sink);  // r_t = t + 1
  ASSERT_EQ(sink.out.size(), 2u);  // t = 0, 1 complete mid-episode
  add_step(acc, 4, 5, true, false, sink);  // s_5 is terminal
  ASSERT_EQ(sink.out.size(), 5u);  // t = 2, 3, 4 flushed, oldest first
  EXPECT_EQ(acc.pending(), 0);
  struct Tail {
    float obs, reward;
  };
  const Tail tail[] = {
      {2, 6.25f},  // t = 2, m = 3: 3 + 0.5 * 4 + 0.25 * 5
      {3, 6.5f},   // t = 3, m = 2: 4 + 0.5 * 5
      {4, 5.0f},   // t = 4, m = 1: 5
  };
  for (int i = 0; i < 3; ++i) {
    const Emitted& e = sink.out[2 + i];
    EXPECT_EQ(e.obs, std::vector<float>{tail[i].obs}) << i;
    EXPECT_EQ(e.reward, tail[i].reward) << i;
    EXPECT_EQ(e.discount, 0.0f) << i;                    // no bootstrap past a terminal state
    EXPECT_EQ(e.next_obs, std::vector<float>{5.0f}) << i;  // s_5
    EXPECT_TRUE(e.terminated) << i;
    EXPECT_FALSE(e.truncated) << i;
  }
}

TEST(NStepAccumulatorTest, TruncationFlushesTheTailBootstrappingFromTheLastObservation) {
  NStepAccumulator acc(3, kGamma, 1, 1);
  Collector sink;
  for (int t = 0; t < 4; ++t) add_step(acc, t, t + 1, false, false, sink);  // r_t = t + 1
  add_step(acc, 4, 5, false, true, sink);  // time limit at s_5
  ASSERT_EQ(sink.out.size(), 5u);
  EXPECT_EQ(acc.pending(), 0);
  struct Tail {
    float obs, reward, discount;
  };
  const Tail tail[] = {
      {2, 6.25f, 0.125f},  // t = 2, m = 3: 3 + 0.5 * 4 + 0.25 * 5, 0.5^3
      {3, 6.5f, 0.25f},    // t = 3, m = 2: 4 + 0.5 * 5, 0.5^2
      {4, 5.0f, 0.5f},     // t = 4, m = 1: 5, 0.5^1
  };
  for (int i = 0; i < 3; ++i) {
    const Emitted& e = sink.out[2 + i];
    EXPECT_EQ(e.obs, std::vector<float>{tail[i].obs}) << i;
    EXPECT_EQ(e.reward, tail[i].reward) << i;
    EXPECT_EQ(e.discount, tail[i].discount) << i;
    EXPECT_EQ(e.next_obs, std::vector<float>{5.0f}) << i;  // bootstrap from s_5
    EXPECT_FALSE(e.terminated) << i;
    EXPECT_TRUE(e.truncated) << i;
  }
}

TEST(NStepAccumulatorTest, EpisodeShorterThanNIsFlushedWhole) {
  NStepAccumulator acc(5, kGamma, 1, 1);
  Collector sink;
  add_step(acc, 0, 8, false, false, sink);
  add_step(acc, 1, 4, false, false, sink);
  EXPECT_TRUE(sink.out.empty());
  add_step(acc, 2, 2, true, false, sink);  // terminal after 3 < 5 steps
  ASSERT_EQ(sink.out.size(), 3u);
  EXPECT_EQ(sink.out[0].reward, 10.5f);  // t = 0, m = 3: 8 + 0.5 * 4 + 0.25 * 2
  EXPECT_EQ(sink.out[1].reward, 5.0f);   // t = 1, m = 2: 4 + 0.5 * 2
  EXPECT_EQ(sink.out[2].reward, 2.0f);   // t = 2, m = 1: 2
  for (const Emitted& e : sink.out) {
    EXPECT_EQ(e.discount, 0.0f);
    EXPECT_EQ(e.next_obs, std::vector<float>{3.0f});  // s_3
    EXPECT_TRUE(e.terminated);
  }
  EXPECT_EQ(acc.pending(), 0);
}

TEST(NStepAccumulatorTest, ConsecutiveEpisodesDoNotMix) {
  NStepAccumulator acc(3, kGamma, 1, 1);
  Collector sink;
  add_step(acc, 0, 100, false, false, sink);  // episode A: s = 0, 1, 2
  add_step(acc, 1, 100, false, true, sink);   // cut after 2 steps
  ASSERT_EQ(sink.out.size(), 2u);
  sink.out.clear();
  // Episode B: s = 1000 + t, rewards 1, 2, 3.
  add_step(acc, 0, 1, false, false, sink, 1000);
  add_step(acc, 1, 2, false, false, sink, 1000);
  EXPECT_TRUE(sink.out.empty());  // A's steps are gone: B has only 2 pending
  add_step(acc, 2, 3, false, false, sink, 1000);
  ASSERT_EQ(sink.out.size(), 1u);
  const Emitted& e = sink.out[0];
  EXPECT_EQ(e.obs, std::vector<float>{1000.0f});        // B's s_0
  EXPECT_EQ(e.action, std::vector<float>{1010.0f});     // B's a_0
  EXPECT_EQ(e.reward, 2.75f);                           // 1 + 0.5 * 2 + 0.25 * 3, no 100s
  EXPECT_EQ(e.discount, 0.125f);                        // 0.5^3
  EXPECT_EQ(e.next_obs, std::vector<float>{1003.0f});   // B's s_3
  EXPECT_FALSE(e.truncated);                            // A's flag is not carried over
}

// The message of the std::invalid_argument `f` throws (fails the test if none).
template <class F>
std::string invalid_argument_of(F&& f) {
  try {
    f();
  } catch (const std::invalid_argument& e) {
    return e.what();
  }
  ADD_FAILURE() << "no std::invalid_argument";
  return "";
}

TEST(NStepAccumulatorTest, RefusesInvalidParametersNamingTheValue) {
  using ::testing::HasSubstr;
  constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
  EXPECT_THAT(invalid_argument_of([] { NStepAccumulator(0, 0.9, 1, 1); }),
              HasSubstr("n must be >= 1, got 0"));
  EXPECT_THAT(invalid_argument_of([] { NStepAccumulator(-2, 0.9, 1, 1); }), HasSubstr("got -2"));
  EXPECT_THAT(invalid_argument_of([] { NStepAccumulator(3, -0.1, 1, 1); }),
              HasSubstr("gamma must be in [0, 1], got -0.1"));
  EXPECT_THAT(invalid_argument_of([] { NStepAccumulator(3, 1.5, 1, 1); }), HasSubstr("got 1.5"));
  EXPECT_THAT(invalid_argument_of([&] { NStepAccumulator(3, kNaN, 1, 1); }),
              HasSubstr("gamma"));
  EXPECT_THAT(invalid_argument_of([] { NStepAccumulator(3, 0.9, 0, 1); }),
              HasSubstr("obs_dim must be >= 1, got 0"));
  EXPECT_THAT(invalid_argument_of([] { NStepAccumulator(3, 0.9, 1, -1); }),
              HasSubstr("action_dim must be >= 1, got -1"));
  EXPECT_NO_THROW(NStepAccumulator(1, 0.0, 1, 1));  // the bounds themselves are valid
  EXPECT_NO_THROW(NStepAccumulator(1, 1.0, 1, 1));
}

TEST(NStepAccumulatorTest, RefusesSpansOfTheWrongSizeBeforeRecording) {
  NStepAccumulator acc(2, kGamma, 2, 1);
  Collector sink;
  const std::array<float, 2> s{}, s_next{};
  const std::array<float, 1> short_obs{}, a{};
  const std::array<float, 2> long_action{};
  EXPECT_THROW(acc.add(short_obs, a, 1, s_next, false, false, sink), std::invalid_argument);
  EXPECT_THROW(acc.add(s, long_action, 1, s_next, false, false, sink), std::invalid_argument);
  EXPECT_THROW(acc.add(s, a, 1, short_obs, false, false, sink), std::invalid_argument);
  EXPECT_EQ(acc.pending(), 0);  // nothing recorded
  EXPECT_TRUE(sink.out.empty());
}

TEST(NStepAccumulatorTest, ClearDropsPendingStepsWithoutEmitting) {
  NStepAccumulator acc(3, kGamma, 1, 1);
  Collector sink;
  add_step(acc, 0, 100, false, false, sink);
  add_step(acc, 1, 100, false, false, sink);
  EXPECT_EQ(acc.pending(), 2);
  acc.clear();
  EXPECT_EQ(acc.pending(), 0);
  EXPECT_TRUE(sink.out.empty());  // dropped, not flushed
  // The next episode starts from scratch: three steps give one transition of its own.
  add_step(acc, 0, 1, false, false, sink, 50);
  add_step(acc, 1, 2, false, false, sink, 50);
  add_step(acc, 2, 3, false, false, sink, 50);
  ASSERT_EQ(sink.out.size(), 1u);
  EXPECT_EQ(sink.out[0].obs, std::vector<float>{50.0f});
  EXPECT_EQ(sink.out[0].reward, 2.75f);  // 1 + 0.5 * 2 + 0.25 * 3
}

TEST(NStepAccumulatorTest, CopiesObservationsAndActionsSoCallersMayReuseTheirBuffers) {
  NStepAccumulator acc(3, kGamma, 1, 1);
  Collector sink;
  std::array<float, 1> obs{}, action{}, next_obs{};  // one set of buffers, rewritten each step
  for (int t = 0; t < 3; ++t) {
    obs[0] = float(t);
    action[0] = 10.0f + t;
    next_obs[0] = float(t + 1);
    acc.add(obs, action, 1.0, next_obs, false, false, sink);
  }
  obs[0] = action[0] = next_obs[0] = -1.0f;  // scribble over the caller's memory
  ASSERT_EQ(sink.out.size(), 1u);
  EXPECT_EQ(sink.out[0].obs, std::vector<float>{0.0f});      // s_0 as it was at t = 0
  EXPECT_EQ(sink.out[0].action, std::vector<float>{10.0f});  // a_0 as it was at t = 0
  EXPECT_EQ(sink.out[0].next_obs, std::vector<float>{3.0f});
  // The steps still pending were copied too: flush them after the scribble.
  const std::array<float, 1> last{4.0f};
  obs[0] = 3.0f;
  acc.add(obs, action, 1.0, last, true, false, sink);
  ASSERT_EQ(sink.out.size(), 4u);
  EXPECT_EQ(sink.out[1].obs, std::vector<float>{1.0f});  // s_1
  EXPECT_EQ(sink.out[1].action, std::vector<float>{11.0f});
  EXPECT_EQ(sink.out[2].obs, std::vector<float>{2.0f});  // s_2
  EXPECT_EQ(sink.out[2].action, std::vector<float>{12.0f});
}

TEST(NStepAccumulatorTest, AddAllocatesNothing) {
  NStepAccumulator acc(5, 0.99, 8, 2);
  std::array<float, 8> obs{}, next_obs{};
  std::array<float, 2> action{};
  double total = 0;
  int emitted = 0;
  auto sink = [&](const replay::TransitionView& t) {
    total += t.reward + t.discount + t.observation[0];
    ++emitted;
  };
  AllocationCounter counter;
  for (int t = 0; t < 1000; ++t) {
    obs[0] = float(t);
    acc.add(obs, action, 1.0, next_obs, t % 97 == 96, t % 101 == 100, sink);
  }
  acc.clear();
  const long allocations = counter.count();
  EXPECT_EQ(allocations, 0);
  EXPECT_GT(emitted, 900);
}

// A step of a random episode, owned.
struct Step {
  std::vector<float> obs, action;
  double reward;
};

// The definition, computed per transition from the whole episode: s_0..s_T (T = steps),
// ended by `terminated` / `truncated` at s_T.
std::vector<Emitted> reference(const std::vector<Step>& steps, const std::vector<float>& final_obs,
                               bool terminated, bool truncated, int n, double gamma) {
  const int T = static_cast<int>(steps.size());
  std::vector<Emitted> out;
  for (int t = 0; t < T; ++t) {
    const int m = std::min(n, T - t);
    const bool reaches_end = t + m == T;
    double ret = 0;
    for (int k = 0; k < m; ++k) ret += std::pow(gamma, k) * steps[t + k].reward;
    const bool term = reaches_end && terminated;
    const bool trunc = reaches_end && truncated;
    const double discount = term ? 0.0 : std::pow(gamma, m);
    out.push_back({steps[t].obs, steps[t].action, float(ret), float(discount),
                   t + m == T ? final_obs : steps[t + m].obs, term, trunc});
  }
  return out;
}

TEST(NStepAccumulatorTest, MatchesBruteForceReferenceOnRandomEpisodes) {
  constexpr int kObsDim = 3, kActionDim = 2;
  constexpr double gamma = 0.97;
  for (int n : {1, 2, 3, 5}) {
    SCOPED_TRACE("n = " + std::to_string(n));
    Rng rng(20240601 + n);
    NStepAccumulator acc(n, gamma, kObsDim, kActionDim);
    Collector sink;
    std::vector<Emitted> expected;
    for (int episode = 0; episode < 60; ++episode) {
      const int T = 1 + static_cast<int>(rng.below(12));  // 1..12 steps: shorter and longer than n
      const uint64_t end = rng.below(3);  // 0 terminated, 1 truncated, 2 both
      const bool terminated = end != 1, truncated = end != 0;
      std::vector<Step> steps(T);
      std::vector<float> obs(kObsDim);
      for (float& x : obs) x = float(rng.normal());
      for (int t = 0; t < T; ++t) {
        steps[t].obs = obs;
        steps[t].action.resize(kActionDim);
        for (float& x : steps[t].action) x = float(rng.uniform(-1, 1));
        steps[t].reward = 10 * rng.normal();
        std::vector<float> next(kObsDim);
        for (float& x : next) x = float(rng.normal());
        const bool last = t == T - 1;
        acc.add(steps[t].obs, steps[t].action, steps[t].reward, next, last && terminated,
                last && truncated, sink);
        obs = next;
      }
      EXPECT_EQ(acc.pending(), 0);
      const std::vector<Emitted> ref = reference(steps, obs, terminated, truncated, n, gamma);
      expected.insert(expected.end(), ref.begin(), ref.end());
    }
    ASSERT_EQ(sink.out.size(), expected.size());
    for (std::size_t i = 0; i < expected.size(); ++i) {
      SCOPED_TRACE("transition " + std::to_string(i));
      const Emitted& got = sink.out[i];
      const Emitted& want = expected[i];
      EXPECT_EQ(got.obs, want.obs);
      EXPECT_EQ(got.action, want.action);
      // Summation order and pow vs repeated products may differ in the last double bits.
      EXPECT_NEAR(got.reward, want.reward, 1e-5 * (1 + std::abs(want.reward)));
      EXPECT_FLOAT_EQ(got.discount, want.discount);
      EXPECT_EQ(got.next_obs, want.next_obs);
      EXPECT_EQ(got.terminated, want.terminated);
      EXPECT_EQ(got.truncated, want.truncated);
    }
  }
}

}  // namespace
}  // namespace polyak
