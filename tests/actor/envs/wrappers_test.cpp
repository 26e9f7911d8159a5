// The observation and action wrappers: their spaces, grayscale against NumPy evaluating
// Gymnasium's own expression, area resizing against hand-computed means, the stacking order
// and the reset padding of FrameStackObservation, action repeat's summed rewards and early
// end, the float interface giving the bytes, refusals naming what a wrapper needs.
#include "actor/envs/wrappers.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <fstream>
#include <iterator>
#include <string>
#include <vector>

#include "actor/envs/car_racing.h"
#include "actor/envs/registry.h"
#include "common/rng.h"
#include "tests/support/command.h"
#include "tests/support/files.h"

namespace polyak {
namespace {

using ::testing::HasSubstr;

// A scripted image environment: reset gives image 0, step t image t (each a fixed random
// image of the shape), reward t, terminated at step `end`.
class ScriptedImages final : public Env {
 public:
  ScriptedImages(std::vector<int> shape, int images, int end = 1000) : end_(end) {
    spec_.id = "Scripted-v0";
    spec_.observation.shape = shape;
    spec_.observation.dtype = Dtype::kUint8;
    const int n = spec_.observation.size();
    spec_.observation.low.assign(std::size_t(n), 0.0f);
    spec_.observation.high.assign(std::size_t(n), 255.0f);
    spec_.action = Space({-1.0f}, {1.0f});
    spec_.max_episode_steps = 1000;
    Rng rng(9);
    images_.resize(std::size_t(images));
    for (auto& image : images_) {
      for (int i = 0; i < n; ++i) image.push_back(uint8_t(rng.below(256)));
    }
  }
  const EnvSpec& spec() const override { return spec_; }
  void reset(std::optional<uint64_t>, std::span<float> obs) override {
    t_ = 0;
    for (std::size_t i = 0; i < obs.size(); ++i) obs[i] = images_[0][i];
  }
  StepResult step(std::span<const float>, std::span<float> obs) override {
    ++t_;
    for (std::size_t i = 0; i < obs.size(); ++i) obs[i] = image()[i];
    return {double(t_), t_ >= end_, false};
  }
  void reset_bytes(std::optional<uint64_t>, std::span<uint8_t> obs) override {
    t_ = 0;
    std::ranges::copy(images_[0], obs.begin());
  }
  StepResult step_bytes(std::span<const float>, std::span<uint8_t> obs) override {
    ++t_;
    std::ranges::copy(image(), obs.begin());
    return {double(t_), t_ >= end_, false};
  }
  void set_state(std::span<const double>, std::span<float>) override {}
  std::vector<std::string> state_names() const override { return {}; }
  const std::vector<uint8_t>& image(int t) const { return images_[std::size_t(t) % images_.size()]; }

 private:
  const std::vector<uint8_t>& image() const { return image(t_); }
  EnvSpec spec_;
  std::vector<std::vector<uint8_t>> images_;
  int t_ = 0, end_;
};

TEST(WrappersTest, TheWrappedSpecHasTheShapesAndTimeLimitOfTheWrappers) {
  WrapperOptions o;
  o.action_repeat = 4;
  o.grayscale = true;
  o.resize = std::array<int, 2>{84, 84};
  o.frame_stack = 4;
  const EnvSpec s = wrapped_spec(env_spec("CarRacing-v3"), o);
  EXPECT_EQ(s.id, "CarRacing-v3+repeat4+gray+resize84x84+stack4");
  EXPECT_EQ(s.observation.shape, (std::vector<int>{4, 84, 84}));
  EXPECT_EQ(s.observation.dtype, Dtype::kUint8);
  EXPECT_EQ(s.observation.size(), 4 * 84 * 84);
  EXPECT_EQ(int(s.observation.high.size()), 4 * 84 * 84);
  EXPECT_EQ(s.max_episode_steps, 250);
  EXPECT_EQ(s.action.size(), 3);
  auto env = wrap_env(make_env("CarRacing-v3"), o);
  EXPECT_EQ(env->spec().id, s.id);
  std::vector<uint8_t> obs(std::size_t(s.observation.size()));
  env->reset_bytes(0, obs);
  const std::vector<float> gas = {0.0f, 0.5f, 0.0f};
  for (int t = 0; t < 3; ++t) env->step_bytes(gas, obs);
  WrapperOptions stack_only;
  stack_only.frame_stack = 3;
  EXPECT_EQ(wrapped_spec(env_spec("Pendulum-v1"), stack_only).observation.shape, (std::vector<int>{3, 3}));
}

TEST(WrappersTest, RefusalsNameTheWrapperAndWhatItNeeds) {
  auto refusal = [](const char* id, WrapperOptions o) {
    try {
      (void)wrapped_spec(env_spec(id), o);
    } catch (const std::invalid_argument& e) {
      return std::string(e.what());
    }
    return std::string("accepted");
  };
  WrapperOptions gray;
  gray.grayscale = true;
  EXPECT_THAT(refusal("Pendulum-v1", gray), HasSubstr("Pendulum-v1 (Box(float32, [3])): grayscale needs an RGB image"));
  WrapperOptions resize;
  resize.resize = std::array<int, 2>{0, 84};
  EXPECT_THAT(refusal("CarRacing-v3", resize), HasSubstr("resize needs a height and width >= 1, got 0 x 84"));
  resize.resize = std::array<int, 2>{8, 8};
  EXPECT_THAT(refusal("LunarLanderContinuous-v3", resize), HasSubstr("resize needs an image"));
  WrapperOptions stack;
  stack.frame_stack = 0;
  EXPECT_THAT(refusal("CarRacing-v3", stack), HasSubstr("frame_stack must be >= 1, got 0"));
  EXPECT_THROW(wrap_env(make_env("Pendulum-v1"), gray), std::invalid_argument);
}

// A wrapped id names its wrappers; parsing it gives them back, and its spec and environment
// are those of the wrappers around the inner one.
TEST(WrappersTest, AWrappedIdParsesBackToItsWrappers) {
  const std::vector<WrapperOptions> cases = {
      {},
      {.action_repeat = 3},
      {.frame_stack = 4},
      {.grayscale = true, .resize = std::array<int, 2>{84, 64}},
      {.action_repeat = 8, .grayscale = true, .resize = std::array<int, 2>{1, 4096}, .frame_stack = 2},
  };
  for (const auto& o : cases) {
    const std::string id = wrapped_spec(env_spec("CarRacing-v3"), o).id;
    SCOPED_TRACE(id);
    const WrappedId w = parse_wrapped_id(id);
    EXPECT_EQ(w.inner, "CarRacing-v3");
    EXPECT_EQ(w.options.action_repeat, o.action_repeat);
    EXPECT_EQ(w.options.grayscale, o.grayscale);
    EXPECT_EQ(w.options.resize, o.resize);
    EXPECT_EQ(w.options.frame_stack, o.frame_stack);
    EXPECT_EQ(wrapped_env_spec(id).observation.shape, wrapped_spec(env_spec("CarRacing-v3"), o).observation.shape);
  }
  const EnvSpec pendulum = wrapped_env_spec("Pendulum-v1+repeat2+stack3");
  EXPECT_EQ(pendulum.observation.size(), 9);
  EXPECT_EQ(pendulum.max_episode_steps, 100);
  auto env = make_wrapped_env("Pendulum-v1+repeat2+stack3");
  EXPECT_EQ(env->id(), "Pendulum-v1+repeat2+stack3");
  EXPECT_EQ(env->observation_space().size(), 9);
  EXPECT_EQ(wrapped_env_spec("Pendulum-v1").id, "Pendulum-v1");
}

TEST(WrappersTest, AWrappedIdThatIsNotWrittenAsWrappedSpecWritesItIsRefusedNamingThePart) {
  auto refusal = [](const char* id) {
    try {
      (void)make_wrapped_env(id);
    } catch (const std::invalid_argument& e) {
      return std::string(e.what());
    }
    return std::string("accepted");
  };
  EXPECT_THAT(refusal("Pendulum-v1+blur"), HasSubstr("'+blur' is not a wrapper; a wrapped id is <id>[+stallN_S_P][+grassP][+pedal][+repeatK][+gray][+resizeHxW][+stackK]"));
  EXPECT_THAT(refusal("Pendulum-v1+stack2+repeat2"), HasSubstr("'+repeat2' is out of order or repeated"));
  EXPECT_THAT(refusal("Pendulum-v1+stack2+stack2"), HasSubstr("'+stack2' is out of order or repeated"));
  EXPECT_THAT(refusal("Pendulum-v1+repeat1"), HasSubstr("'+repeat1' needs a count >= 2"));
  EXPECT_THAT(refusal("Pendulum-v1+stack"), HasSubstr("'+stack' needs a count >= 2"));
  EXPECT_THAT(refusal("Pendulum-v1+repeat-3"), HasSubstr("needs a count >= 2"));
  EXPECT_THAT(refusal("CarRacing-v3+resize84"), HasSubstr("'+resize84' needs a size HxW"));
  EXPECT_THAT(refusal("CarRacing-v3+resize84x0"), HasSubstr("needs a size HxW"));
  EXPECT_THAT(refusal("Pendulum-v1+"), HasSubstr("'+' is not a wrapper"));
  EXPECT_THAT(refusal("Pendulum-v1+stack02"), HasSubstr("write it as 'Pendulum-v1+stack2'"));
  EXPECT_THAT(refusal("Pendulum-v1+gray"), HasSubstr("grayscale needs an RGB image"));
  EXPECT_THAT(refusal("NoSuch-v0+stack2"), HasSubstr("NoSuch-v0"));
}

// The [wrappers] of a run's config give the environment it steps.
TEST(WrappersTest, TheRunsEnvironmentIsRunEnvInsideItsWrappers) {
  RunConfig config;
  config.run.env = "CarRacing-v3";
  config.wrappers.action_repeat = 2;
  config.wrappers.grayscale = true;
  config.wrappers.resize = {48, 40};
  config.wrappers.frame_stack = 3;
  EXPECT_EQ(run_env_spec(config).id, "CarRacing-v3+repeat2+gray+resize48x40+stack3");
  EXPECT_EQ(run_env_spec(config).observation.shape, (std::vector<int>{3, 48, 40}));
  EXPECT_EQ(make_run_env(config)->id(), "CarRacing-v3+repeat2+gray+resize48x40+stack3");
  EXPECT_EQ(run_env_spec(RunConfig{}).id, "Pendulum-v1");
}

TEST(WrappersTest, GrayscaleIsGymnasiumsNumpyExpressionBitForBit) {
  WrapperOptions o;
  o.grayscale = true;
  auto inner = std::make_unique<ScriptedImages>(std::vector<int>{16, 12, 3}, 1);
  const std::vector<uint8_t> rgb = inner->image(0);
  auto env = wrap_env(std::move(inner), o);
  std::vector<uint8_t> gray(16 * 12);
  env->reset_bytes(std::nullopt, gray);
  // Gymnasium 1.4.0's GrayscaleObservation, evaluated by Debian's NumPy.
  const TempDir dir;
  const std::string in = (dir.path() / "rgb.u8").string(), out = (dir.path() / "gray.u8").string();
  std::ofstream(in, std::ios::binary).write(reinterpret_cast<const char*>(rgb.data()), std::streamsize(rgb.size()));
  const auto run = test::run_command(std::string(POLYAK_PYTHON3) +
                                     " -c \"import numpy as np; obs = np.fromfile('" + in +
                                     "', np.uint8).reshape(16, 12, 3); np.sum(np.multiply(obs, np.array([0.2125, 0.7154, "
                                     "0.0721])), axis=-1).astype(np.uint8).tofile('" + out + "')\"");
  ASSERT_EQ(run.status, 0) << run.text;
  std::ifstream f(out, std::ios::binary);
  const std::vector<uint8_t> numpy{std::istreambuf_iterator<char>(f), {}};
  EXPECT_EQ(gray, numpy);
  std::vector<float> floats(16 * 12);
  env->reset(std::nullopt, floats);
  for (std::size_t i = 0; i < gray.size(); ++i) ASSERT_EQ(floats[i], float(gray[i])) << i;
}

TEST(WrappersTest, ResizeAveragesTheAreaEachOutputPixelCovers) {
  WrapperOptions o;
  o.resize = std::array<int, 2>{2, 2};
  auto inner = std::make_unique<ScriptedImages>(std::vector<int>{3, 4}, 1);
  const std::vector<uint8_t> in = inner->image(0);
  auto env = wrap_env(std::move(inner), o);
  std::vector<uint8_t> out(4);
  env->reset_bytes(std::nullopt, out);
  // Rows 3 -> 2: output row 0 covers [0, 1.5) (source row 0 whole, half of row 1), row 1
  // [1.5, 3); columns 4 -> 2: two whole columns each. The mean: overlaps x pixels / 3.
  auto px = [&](int y, int x) { return double(in[std::size_t(y * 4 + x)]); };
  for (int oy = 0; oy < 2; ++oy) {
    for (int ox = 0; ox < 2; ++ox) {
      const double rows[2][2] = {{1.0, 0.5}, {0.5, 1.0}};  // overlap of source rows (0, 1) / (1, 2)
      const int r0 = oy == 0 ? 0 : 1;
      double sum = 0;
      for (int k = 0; k < 2; ++k) {
        for (int dx = 0; dx < 2; ++dx) sum += rows[oy][k] * px(r0 + k, 2 * ox + dx);
      }
      EXPECT_EQ(int(out[std::size_t(oy * 2 + ox)]), int(std::lround(sum / 3.0))) << oy << ", " << ox;
    }
  }
}

TEST(WrappersTest, FrameStackGivesTheLastFramesOldestFirstAndPadsWithTheResetFrame) {
  WrapperOptions o;
  o.frame_stack = 3;
  auto inner = std::make_unique<ScriptedImages>(std::vector<int>{2, 2}, 10);
  const ScriptedImages& images = *inner;
  auto env = wrap_env(std::move(inner), o);
  ASSERT_EQ(env->observation_space().shape, (std::vector<int>{3, 2, 2}));
  std::vector<uint8_t> obs(12);
  auto expect_frames = [&](std::vector<int> ts) {
    for (int k = 0; k < 3; ++k) {
      const std::vector<uint8_t> got(obs.begin() + 4 * k, obs.begin() + 4 * (k + 1));
      EXPECT_EQ(got, images.image(ts[std::size_t(k)])) << "slot " << k;
    }
  };
  env->reset_bytes(std::nullopt, obs);
  expect_frames({0, 0, 0});
  const std::vector<float> a = {0.0f};
  env->step_bytes(a, obs);
  expect_frames({0, 0, 1});
  env->step_bytes(a, obs);
  env->step_bytes(a, obs);
  env->step_bytes(a, obs);
  expect_frames({2, 3, 4});
  std::vector<float> floats(12);
  env->step(a, floats);  // the float interface: frames 3, 4, 5 as floats
  for (int i = 0; i < 4; ++i) EXPECT_EQ(floats[std::size_t(8 + i)], float(images.image(5)[std::size_t(i)]));
  env->reset_bytes(std::nullopt, obs);
  expect_frames({0, 0, 0});
}

TEST(WrappersTest, ActionRepeatSumsTheRewardsAndStopsWhenTheEpisodeEnds) {
  WrapperOptions o;
  o.action_repeat = 2;
  auto env = wrap_env(std::make_unique<ScriptedImages>(std::vector<int>{1, 1}, 8, /*end=*/5), o);
  EXPECT_EQ(env->max_episode_steps(), 500);
  std::vector<uint8_t> obs(1);
  env->reset_bytes(std::nullopt, obs);
  const std::vector<float> a = {0.0f};
  StepResult r = env->step_bytes(a, obs);  // inner steps 1, 2
  EXPECT_EQ(r.reward, 3.0);
  EXPECT_FALSE(r.terminated);
  r = env->step_bytes(a, obs);             // 3, 4
  EXPECT_EQ(r.reward, 7.0);
  r = env->step_bytes(a, obs);             // 5, terminated: no sixth step
  EXPECT_EQ(r.reward, 5.0);
  EXPECT_TRUE(r.terminated);
}

// A video of a repeated action shows one frame every k inner frames: it plays in real time
// at the inner rate over k (CarRacing's 50 frames/s, repeat 4: 13, GIF's 8 cs a frame).
TEST(WrappersTest, ActionRepeatRendersAtTheInnerRateOverK) {
  for (const auto& [k, fps] : {std::pair{1, 50}, std::pair{2, 25}, std::pair{4, 13}, std::pair{100, 1}}) {
    WrapperOptions o;
    o.action_repeat = k;
    EXPECT_EQ(wrap_env(make_env("CarRacing-v3"), o)->render_fps(), fps) << k;
  }
}

// The CarRacing document's changes: named in the id and read back, the 2-dim action, no
// reward threshold (Gymnasium's 900 is the unchanged task's); CarRacing-v3 only.
TEST(CarRacingChangesTest, TheIdNamesThemAndTheSpecHasTheirActionAndNoThreshold) {
  const WrapperOptions o{.stall_frames = 100, .stall_speed = 0.5, .stall_penalty = -20, .grass_penalty = 0.05,
                         .pedal = true, .action_repeat = 4, .grayscale = true};
  const EnvSpec s = wrapped_spec(env_spec("CarRacing-v3"), o);
  EXPECT_EQ(s.id, "CarRacing-v3+stall100_0.5_-20+grass0.05+pedal+repeat4+gray");
  EXPECT_EQ(s.action.size(), 2);
  EXPECT_EQ(s.action.low, (std::vector<float>{-1.0f, -1.0f}));
  EXPECT_FALSE(s.reward_threshold.has_value());
  ASSERT_TRUE(s.step_reward.has_value());
  EXPECT_DOUBLE_EQ(s.step_reward->low, 4 * (-100.0 - 20 - 0.05));
  const WrappedId w = parse_wrapped_id(s.id);
  EXPECT_EQ(w.options.stall_frames, 100);
  EXPECT_EQ(w.options.stall_speed, 0.5);
  EXPECT_EQ(w.options.stall_penalty, -20);
  EXPECT_EQ(w.options.grass_penalty, 0.05);
  EXPECT_TRUE(w.options.pedal);
  EXPECT_EQ(wrapped_env_spec(s.id).id, s.id);
  EXPECT_EQ(make_wrapped_env(s.id)->action_space().size(), 2);

  auto refusal = [](auto&& f) {
    try {
      f();
    } catch (const std::invalid_argument& e) {
      return std::string(e.what());
    }
    return std::string("accepted");
  };
  EXPECT_THAT(refusal([] { (void)wrapped_spec(env_spec("LunarLanderContinuous-v3"), {.pedal = true}); }),
              HasSubstr("the CarRacing document's changes of CarRacing-v3 only"));
  EXPECT_THAT(refusal([] { (void)wrapped_spec(env_spec("CarRacing-v3"), {.stall_frames = 10}); }),
              HasSubstr("a stall needs a speed > 0 (m/s), got 0"));
  EXPECT_THAT(refusal([] { (void)parse_wrapped_id("CarRacing-v3+stall100"); }),
              HasSubstr("'+stall100' needs frames_speed_penalty, e.g. +stall100_0.5_-20"));
  EXPECT_THAT(refusal([] { (void)parse_wrapped_id("CarRacing-v3+pedal+grass0.1"); }), HasSubstr("out of order"));
}

// The pedal is gas when positive and brake when negative: the same frames and rewards as the
// 3-dim action (steer, max(p, 0), max(-p, 0)).
TEST(CarRacingChangesTest, ThePedalActionIsGasOrBrake) {
  auto pedal = make_wrapped_env("CarRacing-v3+pedal");
  auto plain = make_env("CarRacing-v3");
  std::vector<uint8_t> a(96 * 96 * 3), b(a.size());
  pedal->reset_bytes(7, a);
  plain->reset_bytes(7, b);
  for (int t = 0; t < 80; ++t) {
    const float steer = 0.4f * std::sin(0.1f * float(t)), p = t < 50 ? 0.8f : -0.6f;
    const std::vector<float> two = {steer, p}, three = {steer, std::max(p, 0.0f), std::max(-p, 0.0f)};
    const StepResult r = pedal->step_bytes(two, a);
    const StepResult q = plain->step_bytes(three, b);
    ASSERT_EQ(r.reward, q.reward) << "step " << t;
    ASSERT_EQ(a, b) << "step " << t;
  }
}

// A car that stands still ends the episode after stall_frames frames with the penalty; the
// frames before pay what the unchanged task pays.
TEST(CarRacingChangesTest, AStandingCarEndsTheEpisodeWithThePenalty) {
  auto stall = make_wrapped_env("CarRacing-v3+stall30_1_-20");
  auto plain = make_env("CarRacing-v3");
  std::vector<float> a(96 * 96 * 3), b(a.size());
  stall->reset(3, a);
  plain->reset(3, b);
  const std::vector<float> idle = {0.0f, 0.0f, 0.0f};
  for (int t = 1; t <= 30; ++t) {
    const StepResult r = stall->step(idle, a);
    const StepResult q = plain->step(idle, b);
    if (t < 30) {
      ASSERT_FALSE(r.terminated) << "frame " << t;
      ASSERT_EQ(r.reward, q.reward) << "frame " << t;
    } else {
      EXPECT_TRUE(r.terminated);
      EXPECT_DOUBLE_EQ(r.reward, q.reward - 20);
    }
  }
  // Moving resets the count: full gas for 30 frames never stalls.
  stall->reset(3, a);
  const std::vector<float> gas = {0.0f, 1.0f, 0.0f};
  for (int t = 1; t <= 60; ++t) ASSERT_FALSE(stall->step(gas, a).terminated) << "frame " << t;
}

// Off the road (no wheel on a road tile, read from an unchanged twin driven alike) every
// frame pays the grass penalty; on it, nothing changes.
TEST(CarRacingChangesTest, EveryFrameOnTheGrassPaysThePenalty) {
  auto grass = make_wrapped_env("CarRacing-v3+grass0.25");
  auto twin = make_env("CarRacing-v3");
  const auto* car = dynamic_cast<const CarRacing*>(twin.get());
  ASSERT_NE(car, nullptr);
  std::vector<float> a(96 * 96 * 3), b(a.size());
  grass->reset(11, a);
  twin->reset(11, b);
  int off = 0, on = 0;
  const std::vector<float> veer = {1.0f, 0.6f, 0.0f};
  for (int t = 0; t < 200; ++t) {
    const StepResult r = grass->step(veer, a);
    const StepResult q = twin->step(veer, b);
    bool on_road = false;
    for (const auto& wheel : car->car().wheels()) on_road = on_road || wheel.road_tiles > 0;
    (on_road ? on : off) += 1;
    ASSERT_DOUBLE_EQ(r.reward, q.reward - (on_road ? 0.0 : 0.25)) << "frame " << t;
    if (q.terminated || q.truncated) break;
  }
  EXPECT_GT(off, 0);
  EXPECT_GT(on, 0);
}

}  // namespace
}  // namespace polyak
