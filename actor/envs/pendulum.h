// Pendulum-v1, a port of Gymnasium 1.x (gymnasium/envs/classic_control/pendulum.py, as
// registered in gymnasium/envs/__init__.py with max_episode_steps=200).
//
// The swing-up problem: a pendulum of mass m and length l hangs from a fixed pivot, a torque
// u in [-2, 2] acts on it, and the cost of a step is
//   angle_normalize(theta)^2 + 0.1 * theta_dot^2 + 0.001 * u^2   (reward = -cost),
// computed from the state before the step. theta = 0 is upright.
//
// State (set_state / state()): theta (rad, unbounded), theta_dot (rad/s, in [-8, 8]).
// Observation: float32 [cos(theta), sin(theta), theta_dot], bounds [-1,-1,-8]..[1,1,8].
// Reset: theta ~ U(-pi, pi), theta_dot ~ U(-1, 1), drawn as Gymnasium draws them: from
// NumPy's default_rng(seed) (common/numpy_random.h), so reset(seed) starts where
// Gymnasium's env.reset(seed=seed) does, bit for bit, and later unseeded resets go on in
// the same stream.
//
// Arithmetic is float64 from the float32 action, as NumPy 1.24 does (see
// tests/data/README.md): trajectories match Gymnasium's to rounding.
#pragma once

#include <array>

#include "actor/envs/env.h"
#include "common/numpy_random.h"

namespace polyak {

class Pendulum final : public Env {
 public:
  Pendulum();

  const EnvSpec& spec() const override { return spec_; }

  void reset(std::optional<uint64_t> seed, std::span<float> obs) override;
  // Allocation-free. Throws std::logic_error before the first reset/set_state and
  // std::invalid_argument on spans of the wrong size.
  StepResult step(std::span<const float> action, std::span<float> obs) override;
  void set_state(std::span<const double> state, std::span<float> obs) override;
  std::vector<std::string> state_names() const override { return {"theta", "theta_dot"}; }

  // Gymnasium's render(): a 500x500 white frame spanning [-2.2, 2.2] in both axes, the rod
  // (length 1, width 0.2) from the pivot at angle theta from upright, counter-clockwise, a
  // disc at each end of it and the black axle. The torque arrow image is not drawn. Draws
  // to fit canvas.width() (frame_size() is the reference); allocates nothing.
  std::array<int, 2> frame_size() const override { return {500, 500}; }
  int render_fps() const override { return 30; }  // pendulum.py: metadata render_fps
  void render(Canvas& canvas) const override;

  // Gymnasium's env.unwrapped.state: {theta, theta_dot}.
  std::array<double, 2> state() const { return {theta_, theta_dot_}; }

 private:
  void write_observation(std::span<float> obs) const;

  const EnvSpec& spec_ = env_spec("Pendulum-v1");
  np::Generator rng_{0};  // Gymnasium's np_random; until reset(seed) the stream of seed 0
  double theta_ = 0.0;
  double theta_dot_ = 0.0;
  int elapsed_steps_ = 0;  // Gymnasium's TimeLimit wrapper, counted since the last reset
  bool started_ = false;
};

}  // namespace polyak
