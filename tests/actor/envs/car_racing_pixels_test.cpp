// CarRacing-v3's observations against Gymnasium 1.4.0's, run at test time: the same seed and
// the same 50 random actions (tests/actor/envs/gymnasium_car_racing_frames.py), the mean
// absolute difference of every 96 x 96 x 3 frame at most 2 (of 255). The oracle is the
// Gymnasium that deploy/setup.sh installs into build/gymnasium-venv (POLYAK_GYMNASIUM_PYTHON
// overrides it); without it the test fails and says how to get it.
#include <gtest/gtest.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <string>
#include <vector>

#include "actor/envs/car_racing.h"
#include "tests/actor/envs/reference_csv.h"
#include "tests/support/command.h"
#include "tests/support/files.h"

namespace polyak {
namespace {

std::string gymnasium_python() {
  if (const char* p = std::getenv("POLYAK_GYMNASIUM_PYTHON")) return p;
  return std::string(POLYAK_SOURCE_DIR) + "/build/gymnasium-venv/bin/python";
}

struct Reference {
  std::vector<std::vector<float>> actions;
  std::vector<uint8_t> frames;  // (steps + 1) x 96 x 96 x 3
  testing::Csv steps;
};

Reference run_gymnasium(uint64_t seed, int steps, bool discrete, bool randomize, const std::string& dir) {
  const std::string python = gymnasium_python();
  if (!std::filesystem::exists(python)) {
    ADD_FAILURE() << "no Gymnasium oracle at " << python << ": run deploy/setup.sh (it installs gymnasium, box2d "
                  << "and pygame into build/gymnasium-venv), or set POLYAK_GYMNASIUM_PYTHON";
    return {{}, {}, testing::Csv::from_string("step\n")};
  }
  const std::string cmd = python + " " + POLYAK_SOURCE_DIR + "/tests/actor/envs/gymnasium_car_racing_frames.py " +
                          std::to_string(seed) + " " + std::to_string(steps) + " " + dir + (discrete ? " --discrete" : "") +
                          (randomize ? " --randomize" : "");
  const test::CommandOutput out = test::run_command(cmd);
  EXPECT_EQ(out.status, 0) << out.text;
  Reference ref{{}, {}, testing::Csv::read(dir + "/steps.csv")};
  const testing::Csv actions = testing::Csv::read(dir + "/actions.csv");
  for (std::size_t r = 0; r < actions.rows(); ++r) {
    if (discrete) {
      ref.actions.push_back({float(actions.number(r, "a0"))});
    } else {
      ref.actions.push_back({float(actions.number(r, "a0")), float(actions.number(r, "a1")), float(actions.number(r, "a2"))});
    }
  }
  std::ifstream f(dir + "/frames.u8", std::ios::binary);
  ref.frames.assign(std::istreambuf_iterator<char>(f), {});
  return ref;
}

double mean_abs_diff(std::span<const uint8_t> a, std::span<const uint8_t> b) {
  double sum = 0;
  for (std::size_t i = 0; i < a.size(); ++i) sum += std::abs(int(a[i]) - int(b[i]));
  return sum / double(a.size());
}

// `limit`: the largest mean absolute difference allowed on a frame.
void expect_frames_match(uint64_t seed, bool discrete, bool randomize = false, bool exact = false, double limit = 2.0) {
  SCOPED_TRACE("seed " + std::to_string(seed) + (discrete ? " discrete" : "") + (randomize ? " domain_randomize" : "") +
               (exact ? " exact_pixels" : ""));
  constexpr int kSteps = 50;
  const TempDir dir;
  const Reference ref = run_gymnasium(seed, kSteps, discrete, randomize, dir.path().string());
  ASSERT_EQ(ref.actions.size(), std::size_t(kSteps));
  ASSERT_EQ(ref.frames.size(), std::size_t(kSteps + 1) * CarRacing::kObservationSize);

  CarRacingOptions options;
  options.continuous = !discrete;
  options.domain_randomize = randomize;
  options.exact_pixels = exact;
  CarRacing env(options);
  std::vector<float> obs(CarRacing::kObservationSize);
  env.reset(seed, obs);
  double worst = 0;
  int worst_frame = 0;
  for (int t = 0; t <= kSteps; ++t) {
    if (t > 0) {
      const StepResult r = env.step(ref.actions[static_cast<std::size_t>(t - 1)], obs);
      EXPECT_NEAR(r.reward, ref.steps.number(static_cast<std::size_t>(t - 1), "reward"), 1e-9) << "step " << t;
    }
    const std::span<const uint8_t> theirs(ref.frames.data() + std::size_t(t) * CarRacing::kObservationSize,
                                          CarRacing::kObservationSize);
    const double mad = mean_abs_diff(env.pixels(), theirs);
    EXPECT_LE(mad, limit) << "frame " << t;
    if (mad > worst) {
      worst = mad;
      worst_frame = t;
    }
  }
  std::printf("seed %llu%s%s%s: largest mean absolute difference %.4f (frame %d of %d)\n",
              static_cast<unsigned long long>(seed), discrete ? " discrete" : "", randomize ? " domain_randomize" : "",
              exact ? " exact_pixels" : "", worst, worst_frame, kSteps);
}

TEST(CarRacingPixelsTest, ObservationsMatchGymnasiumsWithinTwoOf255) {
  for (uint64_t seed : {0u, 1u, 2u}) expect_frames_match(seed, false);
}

// Drawn at 1000 x 800 with pygame's rules and smooth-scaled: Gymnasium's frame but for the
// return counter's digits (about 0.5 of 255 on average over the frame).
TEST(CarRacingPixelsTest, ExactPixelsDifferOnlyByTheReturnCounter) {
  for (uint64_t seed : {0u, 2u}) expect_frames_match(seed, false, false, /*exact=*/true, /*limit=*/0.6);
}

TEST(CarRacingPixelsTest, DiscreteObservationsMatchGymnasiumsWithinTwoOf255) { expect_frames_match(7, true); }

// Random colours (floats such as 133.76, truncated as pygame reads a colour) on every reset.
TEST(CarRacingPixelsTest, DomainRandomisedObservationsMatchGymnasiumsWithinTwoOf255) { expect_frames_match(11, false, true); }

}  // namespace
}  // namespace polyak
