// Test helper: reads the small CSV files of tests/data (Gymnasium reference trajectories)
// and the CSV written by run_rollout, by column name.
#pragma once

#include <gtest/gtest.h>

#include <array>
#include <cstdlib>
#include <fstream>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>

#include "actor/envs/env.h"

namespace polyak::testing {

class Csv {
 public:
  static Csv parse(std::istream& in) {
    Csv csv;
    std::string line;
    if (std::getline(in, line)) csv.header_ = split(line);
    while (std::getline(in, line)) {
      if (!line.empty() && line != "\r") csv.rows_.push_back(split(line));
    }
    return csv;
  }
  static Csv read(const std::string& path) {
    std::ifstream in(path);
    if (!in) throw std::runtime_error("cannot open " + path);
    return parse(in);
  }
  static Csv from_string(const std::string& text) {
    std::istringstream in(text);
    return parse(in);
  }
  // A file of tests/data.
  static Csv data(const std::string& name) { return read(std::string(POLYAK_TEST_DATA_DIR) + "/" + name); }

  const std::vector<std::string>& header() const { return header_; }
  std::size_t rows() const { return rows_.size(); }
  const std::vector<std::string>& row(std::size_t r) const { return rows_.at(r); }

  std::size_t column(const std::string& name) const {
    for (std::size_t c = 0; c < header_.size(); ++c) {
      if (header_[c] == name) return c;
    }
    throw std::out_of_range("no column " + name);
  }
  const std::string& cell(std::size_t r, const std::string& name) const {
    return rows_.at(r).at(column(name));
  }
  double number(std::size_t r, const std::string& name) const {
    const std::string& text = cell(r, name);
    if (text.empty()) throw std::runtime_error("empty cell " + name);
    return std::strtod(text.c_str(), nullptr);
  }
  int flag(std::size_t r, const std::string& name) const { return std::stoi(cell(r, name)); }

 private:
  static std::vector<std::string> split(std::string line) {
    if (!line.empty() && line.back() == '\r') line.pop_back();  // the seed files end lines with CRLF
    std::vector<std::string> fields;
    std::string field;
    std::istringstream in(line);
    while (std::getline(in, field, ',')) fields.push_back(field);
    if (!line.empty() && line.back() == ',') fields.emplace_back();  // trailing empty cell
    return fields;
  }

  std::vector<std::string> header_;
  std::vector<std::vector<std::string>> rows_;
};

// Starts `env` (an environment with set_state and a two-variable state()) from state_* of
// row 0 of tests/data/<env id>_seed<seed>.csv, applies the recorded actions and compares
// every later row with what Gymnasium returned: observations, rewards and internal state to
// 1e-5 (absolute), flags exactly. `extra(t)` adds per-step checks.
template <class E, class Extra>
void expect_matches_gymnasium_reference(E& env, int seed, Extra&& extra) {
  constexpr double kTolerance = 1e-5;
  SCOPED_TRACE(env.id() + " seed " + std::to_string(seed));
  const Csv ref = Csv::data(env.id() + "_seed" + std::to_string(seed) + ".csv");
  ASSERT_EQ(ref.rows(), 201u);
  const std::size_t obs_dim = static_cast<std::size_t>(env.observation_space().size());
  std::vector<float> obs(obs_dim);
  const std::array<double, 2> start{ref.number(0, "state_0"), ref.number(0, "state_1")};
  env.set_state(start, obs);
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
