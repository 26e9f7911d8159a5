// MountainCarContinuous-v0, a port of Gymnasium 1.x
// (gymnasium/envs/classic_control/continuous_mountain_car.py, registered in
// gymnasium/envs/__init__.py with max_episode_steps=999).
//
// An under-powered car in a valley must reach the flag at position >= 0.45 on the right hill.
// A step applies force = clip(action, -1, 1):
//   velocity += force * 0.0015 - 0.0025 * cos(3 * position), clipped to [-0.07, 0.07]
//   position += velocity, clipped to [-1.2, 0.6]; at the left wall a leftward velocity is 0
// and is rewarded (terminated ? 100 : 0) - 0.1 * action^2 with the UNclipped action.
//
// State (set_state / state()): position, velocity. Observation: float32 [position, velocity],
// bounds [-1.2, -0.07]..[0.6, 0.07]. Reset: position ~ U(-0.6, -0.4), velocity 0, drawn as
// Gymnasium draws it, from NumPy's default_rng(seed) (common/numpy_random.h): reset(seed)
// starts where Gymnasium's env.reset(seed=seed) does, bit for bit.
//
// Rounding as in Gymnasium: the state after reset is float64, but every step computes in
// float64 and then stores the state as np.float32, so state() holds float32 values after the
// first step; termination is decided on the float64 values before that rounding.
#pragma once

#include <array>

#include "actor/envs/env.h"
#include "common/numpy_random.h"

namespace polyak {

class MountainCarContinuous final : public Env {
 public:
  MountainCarContinuous();

  const EnvSpec& spec() const override { return spec_; }

  void reset(std::optional<uint64_t> seed, std::span<float> obs) override;
  // Allocation-free. Throws std::logic_error before the first reset/set_state and
  // std::invalid_argument on spans of the wrong size.
  StepResult step(std::span<const float> action, std::span<float> obs) override;
  void set_state(std::span<const double> state, std::span<float> obs) override;
  std::vector<std::string> state_names() const override { return {"position", "velocity"}; }

  // Gymnasium's render(): a 600x400 white frame spanning positions [-1.2, 0.6], the hill
  // y = 0.45 sin(3x) + 0.55 as a black line, the black car body tilted by cos(3 position)
  // radians with its two grey wheels, and the flag at the goal position 0.45. Draws to fit
  // canvas.width() (frame_size() is the reference); allocates nothing.
  std::array<int, 2> frame_size() const override { return {600, 400}; }
  int render_fps() const override { return 30; }  // continuous_mountain_car.py: metadata
  void render(Canvas& canvas) const override;

  // Gymnasium's env.unwrapped.state: {position, velocity}.
  std::array<double, 2> state() const { return {position_, velocity_}; }

 private:
  void write_observation(std::span<float> obs) const;

  const EnvSpec& spec_ = env_spec("MountainCarContinuous-v0");
  np::Generator rng_{0};  // Gymnasium's np_random; until reset(seed) the stream of seed 0
  double position_ = 0.0;
  double velocity_ = 0.0;
  int elapsed_steps_ = 0;  // Gymnasium's TimeLimit wrapper, counted since the last reset
  bool started_ = false;
};

}  // namespace polyak
