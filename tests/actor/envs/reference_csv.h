// Test helper: reads the small CSV files of tests/data (Gymnasium reference trajectories)
// and the CSV written by run_rollout, by column name (a CsvTable: rows as wide as the header,
// numbers finite).
#pragma once

#include <gtest/gtest.h>

#include <array>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>

#include "actor/envs/env.h"
#include "common/csv.h"

namespace polyak::testing {

// A CsvTable (common/csv.h) with the calls these tests make.
class Csv {
 public:
  static Csv parse(std::istream& in, const std::string& source = "the CSV text") {
    return Csv(CsvTable::parse(in, source));
  }
  static Csv read(const std::string& path) { return Csv(CsvTable::read(path)); }
  static Csv from_string(const std::string& text) {
    std::istringstream in(text);
    return parse(in);
  }
  // A file of tests/data.
  static Csv data(const std::string& name) { return read(std::string(POLYAK_TEST_DATA_DIR) + "/" + name); }

  const std::vector<std::string>& header() const { return table_.header(); }
  std::size_t rows() const { return table_.rows(); }
  const std::vector<std::string>& row(std::size_t r) const { return table_.row(r); }
  std::size_t column(const std::string& name) const { return table_.column(name); }
  const std::string& cell(std::size_t r, const std::string& name) const { return table_.cell(r, name); }
  double number(std::size_t r, const std::string& name) const { return table_.number(r, name); }
  int flag(std::size_t r, const std::string& name) const { return std::stoi(cell(r, name)); }

 private:
  explicit Csv(CsvTable table) : table_(std::move(table)) {}
  CsvTable table_;
};

// How a reference run starts: from state_* of its row 0 (set_state), or from its seed alone
// (reset(seed), which must then draw Gymnasium's state bit for bit).
enum class Start { kRecordedState, kSeed };

// Starts `env` (an environment with set_state and a two-variable state()) as `start` says
// for tests/data/<env id>_seed<seed>.csv, applies the recorded actions and compares every
// later row with what Gymnasium returned: observations, rewards and internal state to 1e-5
// (absolute), flags exactly. `extra(t)` adds per-step checks.
template <class E, class Extra>
void expect_matches_gymnasium_reference(E& env, int seed, Extra&& extra, Start start = Start::kRecordedState) {
  constexpr double kTolerance = 1e-5;
  SCOPED_TRACE(env.id() + " seed " + std::to_string(seed));
  const Csv ref = Csv::data(env.id() + "_seed" + std::to_string(seed) + ".csv");
  ASSERT_EQ(ref.rows(), 201u);
  const std::size_t obs_dim = static_cast<std::size_t>(env.observation_space().size());
  std::vector<float> obs(obs_dim);
  const std::array<double, 2> recorded{ref.number(0, "state_0"), ref.number(0, "state_1")};
  if (start == Start::kSeed) {
    env.reset(uint64_t(seed), obs);
    // 17 significant digits round-trip: Gymnasium's float64 state, exactly.
    EXPECT_EQ(env.state()[0], recorded[0]);
    EXPECT_EQ(env.state()[1], recorded[1]);
  } else {
    env.set_state(recorded, obs);
  }
  for (std::size_t i = 0; i < obs_dim; ++i) EXPECT_NEAR(obs[i], ref.number(0, "obs_" + std::to_string(i)), kTolerance);

  for (std::size_t t = 1; t < ref.rows(); ++t) {
    SCOPED_TRACE("t = " + std::to_string(t));
    const std::array<float, 1> action{static_cast<float>(ref.number(t, "action_0"))};
    const StepResult result = env.step(action, obs);
    for (std::size_t i = 0; i < obs_dim; ++i) {
      EXPECT_NEAR(obs[i], ref.number(t, "obs_" + std::to_string(i)), kTolerance);
    }
    EXPECT_NEAR(result.reward, ref.number(t, "reward"), kTolerance);
    EXPECT_EQ(result.terminated, ref.flag(t, "terminated") == 1);
    EXPECT_EQ(result.truncated, ref.flag(t, "truncated") == 1);
    EXPECT_NEAR(env.state()[0], ref.number(t, "state_0"), kTolerance);
    EXPECT_NEAR(env.state()[1], ref.number(t, "state_1"), kTolerance);
    extra(t);
  }
}

}  // namespace polyak::testing
