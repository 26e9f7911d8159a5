// polyak::np against NumPy itself: the first 10,000 draws of every method, for several
// seeds, equal what Debian's python3-numpy draws (tests/common/numpy_draws.py prints them),
// bit for bit. Without python3-numpy the test fails: deploy/setup.sh installs it.
#include "common/numpy_random.h"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdlib>
#include <numbers>
#include <map>
#include <sstream>
#include <string>
#include <vector>

#include "tests/support/command.h"

namespace polyak::np {
namespace {

constexpr int kDraws = 10000;
const std::vector<uint64_t> kSeeds = {0, 1, 42, 4294967301ULL /* two 32-bit words */, 123456789012345ULL};

// NumPy's lines, by "<case> <seed>", as the words after them.
const std::map<std::string, std::vector<std::string>>& numpy_draws() {
  static const auto draws = [] {
    std::string command = std::string(POLYAK_PYTHON3) + " " + POLYAK_SOURCE_DIR + "/tests/common/numpy_draws.py " +
                          std::to_string(kDraws);
    for (uint64_t s : kSeeds) command += " " + std::to_string(s);
    const auto out = test::run_command(command);
    std::map<std::string, std::vector<std::string>> m;
    if (out.status != 0) {
      ADD_FAILURE() << "the NumPy oracle failed (python3-numpy missing? deploy/setup.sh installs it):\n"
                    << out.text.substr(0, 2000);
      return m;
    }
    std::istringstream lines(out.text);
    for (std::string line; std::getline(lines, line);) {
      std::istringstream words(line);
      std::string name, seed;
      words >> name >> seed;
      auto& v = m[name + " " + seed];
      for (std::string w; words >> w;) v.push_back(w);
    }
    return m;
  }();
  return draws;
}

const std::vector<std::string>& expected(const std::string& name, uint64_t seed) {
  static const std::vector<std::string> none;
  const auto& m = numpy_draws();
  auto it = m.find(name + " " + std::to_string(seed));
  if (it == m.end()) {
    ADD_FAILURE() << "NumPy printed no " << name << " for seed " << seed;
    return none;
  }
  return it->second;
}

double as_double(const std::string& hex) { return std::strtod(hex.c_str(), nullptr); }
uint64_t as_u64(const std::string& s) { return std::strtoull(s.c_str(), nullptr, 10); }
int64_t as_i64(const std::string& s) { return std::strtoll(s.c_str(), nullptr, 10); }

TEST(NumpyRandomTest, SeedSequencePoolsAndStatesAreNumpys) {
  for (uint64_t seed : kSeeds) {
    const SeedSequence ss(seed);
    const auto& pool = expected("pool", seed);
    ASSERT_EQ(pool.size(), 4u);
    for (size_t i = 0; i < 4; ++i) EXPECT_EQ(ss.pool()[i], as_u64(pool[i])) << "seed " << seed << " word " << i;
    const auto s32 = ss.generate_state32(8);
    const auto& e32 = expected("state32", seed);
    ASSERT_EQ(e32.size(), 8u);
    for (size_t i = 0; i < 8; ++i) EXPECT_EQ(s32[i], as_u64(e32[i])) << "seed " << seed << " word " << i;
    const auto s64 = ss.generate_state64(4);
    const auto& e64 = expected("state64", seed);
    ASSERT_EQ(e64.size(), 4u);
    for (size_t i = 0; i < 4; ++i) EXPECT_EQ(s64[i], as_u64(e64[i])) << "seed " << seed << " word " << i;
    const auto spawned = SeedSequence(seed, {3, 1}).generate_state32(6);
    const auto& es = expected("spawned", seed);
    ASSERT_EQ(es.size(), 6u);
    for (size_t i = 0; i < 6; ++i) EXPECT_EQ(spawned[i], as_u64(es[i])) << "seed " << seed << " word " << i;
  }
}

TEST(NumpyRandomTest, Pcg64RawDrawsAndDoublesAreNumpys) {
  for (uint64_t seed : kSeeds) {
    Pcg64 raw(seed);
    const auto& er = expected("raw", seed);
    ASSERT_EQ(er.size(), size_t(kDraws));
    for (int i = 0; i < kDraws; ++i) ASSERT_EQ(raw.next_uint64(), as_u64(er[i])) << "seed " << seed << " draw " << i;
    Generator g(seed);
    const auto& e = expected("random", seed);
    ASSERT_EQ(e.size(), size_t(kDraws));
    for (int i = 0; i < kDraws; ++i) ASSERT_EQ(g.random(), as_double(e[i])) << "seed " << seed << " draw " << i;
  }
}

TEST(NumpyRandomTest, UniformIsNumpysToTheLastBit) {
  for (uint64_t seed : kSeeds) {
    Generator a(seed), b(seed);
    const auto& ea = expected("uniform", seed);
    const auto& eb = expected("uniform_array", seed);
    ASSERT_EQ(ea.size(), size_t(kDraws));
    ASSERT_EQ(eb.size(), size_t(kDraws));
    for (int i = 0; i < kDraws; ++i) {
      ASSERT_EQ(a.uniform(-std::numbers::pi, std::numbers::pi), as_double(ea[i])) << "seed " << seed << " draw " << i;
      ASSERT_EQ(b.uniform(-0.6, -0.4), as_double(eb[i])) << "seed " << seed << " draw " << i;
    }
  }
}

TEST(NumpyRandomTest, IntegersAreNumpysOnEveryRangeWidth) {
  const std::vector<std::pair<int64_t, int64_t>> ranges = {
      {0, 10}, {-9999, 9999}, {3, 4}, {0, int64_t(1) << 32}, {0, (int64_t(1) << 40) + 3},
      {-(int64_t(1) << 62), int64_t(1) << 62}};
  for (uint64_t seed : kSeeds) {
    for (const auto& [low, high] : ranges) {
      Generator g(seed);
      const std::string name = "integers[" + std::to_string(low) + "," + std::to_string(high) + ")";
      const auto& e = expected(name, seed);
      ASSERT_EQ(e.size(), size_t(kDraws)) << name;
      for (int i = 0; i < kDraws; ++i) ASSERT_EQ(g.integers(low, high), as_i64(e[i])) << name << " seed " << seed << " draw " << i;
    }
  }
  Generator g(0);
  EXPECT_THROW(g.integers(5, 5), std::invalid_argument);
}

TEST(NumpyRandomTest, MethodsSharingOneStreamKeepItsBufferedHalves) {
  for (uint64_t seed : kSeeds) {
    Generator g(seed);
    const auto& e = expected("mixed", seed);
    ASSERT_EQ(e.size(), size_t(kDraws));
    for (int i = 0; i + 3 < kDraws; i += 4) {
      ASSERT_EQ(g.integers(0, 7), as_i64(e[i])) << "seed " << seed << " draw " << i;
      ASSERT_EQ(g.random(), as_double(e[i + 1])) << "seed " << seed << " draw " << i + 1;
      ASSERT_EQ(g.integers(0, 5), as_i64(e[i + 2])) << "seed " << seed << " draw " << i + 2;
      ASSERT_EQ(g.uniform(1.0, 2.0), as_double(e[i + 3])) << "seed " << seed << " draw " << i + 3;
    }
  }
}

}  // namespace
}  // namespace polyak::np
