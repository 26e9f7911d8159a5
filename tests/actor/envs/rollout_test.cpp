#include "actor/envs/rollout.h"

#include <gtest/gtest.h>

#include <array>
#include <set>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>

#include "actor/envs/registry.h"
#include "actor/render/canvas.h"
#include "actor/rollout_policies.h"
#include "tests/actor/envs/reference_csv.h"
#include "tests/support/files.h"

namespace polyak {
namespace {

using testing::Csv;

std::string data_path(const std::string& name) { return std::string(POLYAK_TEST_DATA_DIR) + "/" + name; }

// Runs the recorded actions from state_* of row 0 of the reference file and checks that the
// rollout CSV has the same observations, actions, rewards and flags on every row.
void expect_rollout_reproduces_reference(const std::string& env_id, int steps, bool from_seed = false) {
  SCOPED_TRACE(env_id);
  const Csv ref = Csv::data(env_id + "_seed0.csv");
  const auto env = make_env(env_id);
  const int obs_dim = env->observation_space().size();
  ActionsFilePolicy policy(data_path(env_id + "_actions.csv"), 1);

  RolloutOptions options;
  options.env_id = env_id;
  if (from_seed) {
    options.seed = 0;  // the reference's: `polyak rollout --seed 0`, no --state
  } else {
    options.state = std::vector<double>{ref.number(0, "state_0"), ref.number(0, "state_1")};
  }
  options.max_steps = steps;
  std::ostringstream out;
  const std::vector<EpisodeSummary> summaries = run_rollout(options, *env, policy, out);

  const Csv csv = Csv::from_string(out.str());
  ASSERT_EQ(csv.rows(), static_cast<std::size_t>(steps + 1));
  for (std::size_t t = 0; t < csv.rows(); ++t) {
    SCOPED_TRACE("t = " + std::to_string(t));
    EXPECT_EQ(csv.cell(t, "episode"), "0");
    EXPECT_EQ(csv.cell(t, "t"), std::to_string(t));
    for (int i = 0; i < obs_dim; ++i) {
      const std::string column = "obs_" + std::to_string(i);
      EXPECT_NEAR(csv.number(t, column), ref.number(t, column), 1e-5);
    }
    if (t == 0) {
      EXPECT_EQ(csv.cell(t, "action_0"), "");
      EXPECT_EQ(csv.cell(t, "reward"), "");
    } else {
      // Actions are written so that they read back as the same float32.
      EXPECT_EQ(std::strtof(csv.cell(t, "action_0").c_str(), nullptr),
                static_cast<float>(ref.number(t, "action_0")));
      EXPECT_NEAR(csv.number(t, "reward"), ref.number(t, "reward"), 1e-5);
    }
    EXPECT_EQ(csv.flag(t, "terminated"), ref.flag(t, "terminated"));
    EXPECT_EQ(csv.flag(t, "truncated"), ref.flag(t, "truncated"));
  }
  ASSERT_EQ(summaries.size(), 1u);
  EXPECT_EQ(summaries[0].steps, steps);
}

TEST(RolloutTest, ActionsFileFromRecordedStateReproducesPendulumReference) {
  expect_rollout_reproduces_reference("Pendulum-v1", 200);  // ends by the time limit
}

TEST(RolloutTest, ActionsFileFromRecordedStateReproducesMountainCarReference) {
  expect_rollout_reproduces_reference("MountainCarContinuous-v0", 200);  // cut by max_steps
}

TEST(RolloutTest, ActionsFileFromTheSeedAloneReproducesPendulumReference) {
  expect_rollout_reproduces_reference("Pendulum-v1", 200, true);
}

TEST(RolloutTest, ActionsFileFromTheSeedAloneReproducesMountainCarReference) {
  expect_rollout_reproduces_reference("MountainCarContinuous-v0", 200, true);
}

TEST(RolloutTest, WritesHeaderAndResetRowWithEmptyActionAndReward) {
  const auto env = make_env("Pendulum-v1");
  std::istringstream actions("action_0\n0.5\n");
  ActionsFilePolicy policy(actions, 1, "inline");
  RolloutOptions options;
  options.state = std::vector<double>{0.0, 0.0};  // upright at rest: obs = 1, 0, 0
  options.max_steps = 1;
  std::ostringstream out;
  run_rollout(options, *env, policy, out);

  std::istringstream lines(out.str());
  std::string header, row0, row1, rest;
  std::getline(lines, header);
  std::getline(lines, row0);
  std::getline(lines, row1);
  EXPECT_EQ(header, "episode,t,obs_0,obs_1,obs_2,action_0,reward,terminated,truncated");
  EXPECT_EQ(row0, "0,0,1,0,0,,,0,0");
  // One step of u = 0.5 from upright: theta_dot = 3 * 0.5 * 0.05 = 0.075, theta = 0.00375,
  // cost = 0.001 * 0.25.
  const Csv csv = Csv::from_string(out.str());
  EXPECT_EQ(csv.cell(1, "action_0"), "0.5");
  EXPECT_EQ(csv.cell(1, "reward"), "-0.00025");
  EXPECT_FLOAT_EQ(static_cast<float>(csv.number(1, "obs_2")), 0.075f);
  EXPECT_FALSE(std::getline(lines, rest));
}

TEST(RolloutTest, RewardsRoundTripExactly) {
  const auto env = make_env("Pendulum-v1");
  RandomPolicy policy(env->action_space(), Rng(3));
  RolloutOptions options;
  options.seed = 3;
  std::ostringstream out;
  const std::vector<EpisodeSummary> summaries = run_rollout(options, *env, policy, out);
  const Csv csv = Csv::from_string(out.str());
  double sum = 0;
  for (std::size_t t = 1; t < csv.rows(); ++t) sum += csv.number(t, "reward");
  EXPECT_EQ(sum, summaries.at(0).episode_return);  // same doubles, same order of summation
}

TEST(RolloutTest, SeedsTheFirstResetAndContinuesTheStreamForLaterEpisodes) {
  const auto env = make_env("MountainCarContinuous-v0");
  RandomPolicy policy(env->action_space(), Rng(1));
  RolloutOptions options;
  options.seed = 17;
  options.episodes = 2;
  options.max_steps = 3;
  std::ostringstream out;
  const std::vector<EpisodeSummary> summaries = run_rollout(options, *env, policy, out);
  ASSERT_EQ(summaries.size(), 2u);

  const auto fresh = make_env("MountainCarContinuous-v0");
  std::array<float, 2> first{}, second{};
  fresh->reset(17, first);
  fresh->reset(std::nullopt, second);
  const Csv csv = Csv::from_string(out.str());
  ASSERT_EQ(csv.rows(), 8u);  // 2 x (reset row + 3 steps)
  EXPECT_EQ(csv.cell(0, "episode"), "0");
  EXPECT_EQ(static_cast<float>(csv.number(0, "obs_0")), first[0]);
  EXPECT_EQ(csv.cell(4, "episode"), "1");
  EXPECT_EQ(csv.cell(4, "t"), "0");
  EXPECT_EQ(static_cast<float>(csv.number(4, "obs_0")), second[0]);
}

TEST(RolloutTest, EpisodeSeedsResetEveryEpisodeWithItsOwnSeed) {
  const auto env = make_env("Pendulum-v1");
  RandomPolicy policy(env->action_space(), Rng(1));
  RolloutOptions options;
  options.episode_seeds = {9, 4, 9};
  options.episodes = 3;
  options.max_steps = 2;
  std::ostringstream out;
  run_rollout(options, *env, policy, out);
  const auto fresh = make_env("Pendulum-v1");
  std::array<float, 3> nine{}, four{};
  fresh->reset(9, nine);
  fresh->reset(4, four);
  const Csv csv = Csv::from_string(out.str());
  ASSERT_EQ(csv.rows(), 9u);  // 3 x (reset row + 2 steps)
  EXPECT_EQ(static_cast<float>(csv.number(0, "obs_2")), nine[2]);
  EXPECT_EQ(static_cast<float>(csv.number(3, "obs_2")), four[2]);
  EXPECT_EQ(static_cast<float>(csv.number(6, "obs_2")), nine[2]);  // reseeded, not continued

  options.episodes = 2;  // seeds for 3
  EXPECT_THROW(run_rollout(options, *env, policy, out), std::invalid_argument);
}

// Records which frames it was given, and how many distinct images.
class RecordingSink : public FrameSink {
 public:
  bool wants(int episode, int t) const override { return episode == 1 && t % 2 == 0; }
  void add(const Canvas& frame, int episode, int t) override {
    seen.push_back({episode, t});
    images.insert(std::vector<uint8_t>(frame.pixels().begin(), frame.pixels().end()));
  }
  std::vector<std::array<int, 2>> seen;
  std::set<std::vector<uint8_t>> images;
};

TEST(RolloutTest, AFrameSinkGetsTheFramesItWantsAndNoOthers) {
  const auto env = make_env("Pendulum-v1");
  RandomPolicy policy(env->action_space(), Rng(1));
  RecordingSink sink;
  RolloutOptions options;
  options.episodes = 2;
  options.max_steps = 5;
  options.frame_sink = &sink;
  const auto summaries = run_rollout(options, *env, policy);  // no CSV
  ASSERT_EQ(summaries.size(), 2u);
  EXPECT_EQ(sink.seen, (std::vector<std::array<int, 2>>{{1, 0}, {1, 2}, {1, 4}}));
  EXPECT_EQ(sink.images.size(), 3u);  // the pendulum moved between them
}

TEST(RolloutTest, StateOptionStartsEveryEpisodeThere) {
  const auto env = make_env("Pendulum-v1");
  RandomPolicy policy(env->action_space(), Rng(1));
  RolloutOptions options;
  options.state = std::vector<double>{2.0, -0.5};
  options.episodes = 3;
  options.max_steps = 5;
  std::ostringstream out;
  run_rollout(options, *env, policy, out);
  const Csv csv = Csv::from_string(out.str());
  ASSERT_EQ(csv.rows(), 18u);
  for (std::size_t row : {6u, 12u}) {
    EXPECT_EQ(csv.cell(row, "t"), "0");
    for (const char* column : {"obs_0", "obs_1", "obs_2"}) {
      EXPECT_EQ(csv.cell(row, column), csv.cell(0, column));
    }
  }
}

TEST(RolloutTest, EndsEachEpisodeAtTheTimeLimit) {
  const auto env = make_env("Pendulum-v1");
  RandomPolicy policy(env->action_space(), Rng(1));
  RolloutOptions options;
  options.episodes = 2;
  std::ostringstream out;
  const std::vector<EpisodeSummary> summaries = run_rollout(options, *env, policy, out);
  ASSERT_EQ(summaries.size(), 2u);
  for (const EpisodeSummary& s : summaries) {
    EXPECT_EQ(s.steps, 200);
    EXPECT_TRUE(s.truncated);
    EXPECT_FALSE(s.terminated);
  }
  EXPECT_EQ(Csv::from_string(out.str()).rows(), 2u * 201u);
}

TEST(RolloutTest, ControllerCommandDrivesTheRollout) {
  const auto env = make_env("Pendulum-v1");
  // Answers the angular velocity it is shown (the environment clips it to the torque limit).
  CommandPolicy policy(
      "while IFS=, read -r x y w; do [ \"$x\" = reset ] || echo \"$w\"; done", 3, 1);
  RolloutOptions options;
  options.seed = 4;
  options.max_steps = 20;
  std::ostringstream out;
  run_rollout(options, *env, policy, out);
  const Csv csv = Csv::from_string(out.str());
  ASSERT_EQ(csv.rows(), 21u);
  for (std::size_t t = 1; t < csv.rows(); ++t) {
    // Observations travel in the same shortest round-trip form as the CSV's.
    EXPECT_EQ(csv.cell(t, "action_0"), csv.cell(t - 1, "obs_2")) << "t = " << t;
  }
}

TEST(RolloutTest, NoObsLeavesTheObservationColumnsOut) {
  const auto env = make_env("CarRacing-v3");
  RandomPolicy policy(env->action_space(), Rng(3));
  RolloutOptions options;
  options.max_steps = 3;
  options.write_observations = false;
  std::ostringstream out;
  run_rollout(options, *env, policy, out);
  const std::string text = out.str();
  EXPECT_EQ(text.substr(0, text.find('\n')), "episode,t,action_0,action_1,action_2,reward,terminated,truncated");
  const Csv csv = Csv::from_string(text);
  ASSERT_EQ(csv.rows(), 4u);
  EXPECT_EQ(csv.cell(3, "t"), "3");
}

// Width and height from a PNG's IHDR chunk (big-endian, at bytes 16..23).
std::array<uint32_t, 2> png_size(const std::filesystem::path& path) {
  std::ifstream f(path, std::ios::binary);
  unsigned char b[24] = {};
  f.read(reinterpret_cast<char*>(b), 24);
  auto be = [&](int i) { return (uint32_t(b[i]) << 24) | (uint32_t(b[i + 1]) << 16) | (uint32_t(b[i + 2]) << 8) | b[i + 3]; };
  return {be(16), be(20)};
}

TEST(RolloutTest, ObsPngWritesEveryImageObservationAndRefusesVectors) {
  const TempDir dir;
  const auto env = make_env("CarRacing-v3");
  RandomPolicy policy(env->action_space(), Rng(3));
  RolloutOptions options;
  options.max_steps = 2;
  options.obs_png_dir = (dir.path() / "obs").string();
  run_rollout(options, *env, policy);
  for (const char* name : {"ep0_t0000.png", "ep0_t0001.png", "ep0_t0002.png"}) {
    ASSERT_TRUE(std::filesystem::exists(dir.path() / "obs" / name)) << name;
    EXPECT_EQ(png_size(dir.path() / "obs" / name), (std::array<uint32_t, 2>{96, 96})) << name;
  }
  EXPECT_FALSE(std::filesystem::exists(dir.path() / "obs" / "ep0_t0003.png"));

  const auto pendulum = make_env("Pendulum-v1");
  RandomPolicy p2(pendulum->action_space(), Rng(3));
  try {
    run_rollout(options, *pendulum, p2);
    FAIL() << "expected std::invalid_argument";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("needs an image observation"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("Box(float32, [3])"), std::string::npos) << e.what();
  }
}

TEST(RolloutTest, AControllerSeesAnImageAsItsIntegerValues) {
  const auto env = make_env("CarRacing-v3");
  // Answers gas unless a value of the observation line is not a whole number 0..255.
  CommandPolicy policy(
      "while read -r line; do [ \"$line\" = reset ] && continue; "
      "if echo \"$line\" | grep -qvE '^[0-9]+(,[0-9]+)*$'; then echo bad; else echo 0,0.5,0; fi; done",
      96 * 96 * 3, 3);
  RolloutOptions options;
  options.max_steps = 3;
  options.write_observations = false;
  std::ostringstream out;
  run_rollout(options, *env, policy, out);
  const Csv csv = Csv::from_string(out.str());
  ASSERT_EQ(csv.rows(), 4u);
  EXPECT_EQ(csv.cell(1, "action_1"), "0.5");
}

TEST(RolloutTest, RefusesBadOptions) {
  const auto env = make_env("Pendulum-v1");
  RandomPolicy policy(env->action_space(), Rng(1));
  std::ostringstream out;
  RolloutOptions no_episodes;
  no_episodes.episodes = 0;
  EXPECT_THROW(run_rollout(no_episodes, *env, policy, out), std::invalid_argument);
  RolloutOptions other_env;
  other_env.env_id = "MountainCarContinuous-v0";
  EXPECT_THROW(run_rollout(other_env, *env, policy, out), std::invalid_argument);
  RolloutOptions wrong_state;
  wrong_state.state = std::vector<double>{1.0, 2.0, 3.0};
  EXPECT_THROW(run_rollout(wrong_state, *env, policy, out), std::invalid_argument);
  RolloutOptions zero_steps;
  zero_steps.max_steps = 0;
  EXPECT_THROW(run_rollout(zero_steps, *env, policy, out), std::invalid_argument);
}

TEST(RolloutTest, PassesOnThePolicysError) {
  const auto env = make_env("Pendulum-v1");
  std::istringstream actions("action_0\n0.1\n0.2\n");
  ActionsFilePolicy policy(actions, 1, "two.csv");
  RolloutOptions options;
  std::ostringstream out;
  try {
    run_rollout(options, *env, policy, out);
    FAIL() << "expected std::runtime_error";
  } catch (const std::runtime_error& e) {
    EXPECT_STREQ(e.what(), "actions file 'two.csv' ran out after 2 actions");
  }
}

}  // namespace
}  // namespace polyak
