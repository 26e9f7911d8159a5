// `polyak rollout` against Gymnasium's reference trajectories (tests/data, from
// ../shared/ref): from the recorded initial state, the recorded actions reproduce every
// observation and reward to 1e-5 and every terminated/truncated flag exactly.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <map>
#include <sstream>
#include <string>
#include <vector>

#include "tests/support/command.h"

namespace {
namespace fs = std::filesystem;

using Table = std::vector<std::map<std::string, std::string>>;

Table read_csv(const fs::path& path) {
  Table rows;
  std::ifstream in(path);
  std::vector<std::string> header;
  for (std::string line; std::getline(in, line);) {
    if (!line.empty() && line.back() == '\r') line.pop_back();
    std::vector<std::string> cells;
    std::stringstream ss(line);
    for (std::string c; std::getline(ss, c, ',');) cells.push_back(c);
    if (!line.empty() && line.back() == ',') cells.emplace_back();
    if (header.empty()) {
      header = cells;
      continue;
    }
    std::map<std::string, std::string> row;
    for (size_t i = 0; i < header.size() && i < cells.size(); ++i) row[header[i]] = cells[i];
    rows.push_back(row);
  }
  return rows;
}

int run(const std::string& command, std::string* output = nullptr) {
  const auto out = polyak::test::run_command(command);
  if (output) *output = out.text;
  return out.status;
}

struct Case {
  std::string env;
  int obs_dim;
  int seed;
};

class RolloutCliTest : public ::testing::TestWithParam<Case> {};

TEST_P(RolloutCliTest, MatchesGymnasiumFromTheRecordedInitialState) {
  const auto& c = GetParam();
  const std::string data = POLYAK_TEST_DATA_DIR;
  const auto ref = read_csv(data + "/" + c.env + "_seed" + std::to_string(c.seed) + ".csv");
  ASSERT_EQ(ref.size(), 201u);
  std::ostringstream state;
  state.precision(17);
  state << std::stod(ref[0].at("state_0")) << "," << std::stod(ref[0].at("state_1"));
  const fs::path out = fs::temp_directory_path() / ("polyak-rollout-" + std::to_string(getpid()) + "-" + c.env + std::to_string(c.seed) + ".csv");
  std::string log;
  ASSERT_EQ(run(std::string(POLYAK_BIN_DIR) + "/polyak rollout --env " + c.env + " --state " + state.str() +
                    " --actions " + data + "/" + c.env + "_actions.csv --max-steps 200 --out " + out.string(), &log),
            0)
      << log;
  const auto got = read_csv(out);
  fs::remove(out);
  ASSERT_EQ(got.size(), ref.size());
  for (size_t t = 0; t < ref.size(); ++t) {
    ASSERT_EQ(std::stoi(got[t].at("t")), int(t));
    for (int i = 0; i < c.obs_dim; ++i) {
      const std::string k = "obs_" + std::to_string(i);
      ASSERT_NEAR(std::stod(got[t].at(k)), std::stod(ref[t].at(k)), 1e-5) << k << " at t=" << t;
    }
    if (t == 0) {
      EXPECT_EQ(got[t].at("reward"), "");
      EXPECT_EQ(got[t].at("action_0"), "");
      continue;
    }
    ASSERT_NEAR(std::stod(got[t].at("reward")), std::stod(ref[t].at("reward")), 1e-5) << "reward at t=" << t;
    ASSERT_FLOAT_EQ(std::stof(got[t].at("action_0")), std::stof(ref[t].at("action_0"))) << "t=" << t;
    ASSERT_EQ(std::stoi(got[t].at("terminated")), std::stoi(ref[t].at("terminated"))) << "t=" << t;
    ASSERT_EQ(std::stoi(got[t].at("truncated")), std::stoi(ref[t].at("truncated"))) << "t=" << t;
  }
}

INSTANTIATE_TEST_SUITE_P(Reference, RolloutCliTest,
                         ::testing::Values(Case{"Pendulum-v1", 3, 0}, Case{"Pendulum-v1", 3, 1}, Case{"Pendulum-v1", 3, 2},
                                           Case{"MountainCarContinuous-v0", 2, 0}, Case{"MountainCarContinuous-v0", 2, 1},
                                           Case{"MountainCarContinuous-v0", 2, 2}),
                         [](const auto& info) {
                           std::string n = info.param.env + "_seed" + std::to_string(info.param.seed);
                           for (auto& ch : n) if (!isalnum(static_cast<unsigned char>(ch))) ch = '_';
                           return n;
                         });

TEST(RolloutCliErrorsTest, ControllerWithWrongArityIsReportedClearly) {
  std::string log;
  const int code = run(std::string(POLYAK_BIN_DIR) +
                           "/polyak rollout --env Pendulum-v1 --policy-cmd 'while read l; do echo 1,2; done' --out /dev/null",
                       &log);
  EXPECT_NE(code, 0);
  EXPECT_NE(log.find("1"), std::string::npos) << log;
  EXPECT_NE(log.find("2 values"), std::string::npos) << log;
}

TEST(RolloutCliErrorsTest, MissingActionSourceIsAUsageError) {
  std::string log;
  EXPECT_EQ(run(std::string(POLYAK_BIN_DIR) + "/polyak rollout --env Pendulum-v1 --out /dev/null", &log), 2);
  EXPECT_NE(log.find("--actions"), std::string::npos) << log;
}

TEST(RolloutCliErrorsTest, UnknownEnvironmentNamesTheKnownOnes) {
  std::string log;
  EXPECT_EQ(run(std::string(POLYAK_BIN_DIR) + "/polyak rollout --env Nope-v0 --random --out /dev/null", &log), 2);
  EXPECT_NE(log.find("Pendulum-v1"), std::string::npos) << log;
}

}  // namespace
