#include "actor/envs/spec.h"

#include <algorithm>
#include <cmath>
#include <numbers>
#include <stdexcept>

namespace polyak {
namespace {

Space box(std::vector<float> low, std::vector<float> high) { return Space{std::move(low), std::move(high)}; }

// NumPy's float32 of a Python float: the double rounded once to float32.
constexpr float f32(double x) { return static_cast<float>(x); }
constexpr float kPi = f32(std::numbers::pi);

// BipedalWalker.__init__ (Gymnasium 1.x bipedal_walker.py): "5.0 to represent the joints
// moving at maximum 5 x the rated speed", contacts in [-0.0, 5.0], then 10 lidar readings in
// [-1, 1]; actions in [-1, 1]^4.
Space bipedal_walker_observation() {
  Space s = box({-kPi, -5.0f, -5.0f, -5.0f, -kPi, -5.0f, -kPi, -5.0f, -0.0f, -kPi, -5.0f, -kPi, -5.0f, -0.0f},
                {kPi, 5.0f, 5.0f, 5.0f, kPi, 5.0f, kPi, 5.0f, 5.0f, kPi, 5.0f, kPi, 5.0f, 5.0f});
  for (int i = 0; i < 10; ++i) {
    s.low.push_back(-1.0f);
    s.high.push_back(1.0f);
  }
  return s;
}

// CarRacing.__init__: Box(low=0, high=255, shape=(STATE_H, STATE_W, 3), dtype=np.uint8).
Space car_racing_observation() {
  Space s;
  s.shape = {96, 96, 3};
  s.dtype = Dtype::kUint8;
  s.low.assign(96 * 96 * 3, 0.0f);
  s.high.assign(96 * 96 * 3, 255.0f);
  return s;
}

Space discrete(int n) {
  Space s;
  s.discrete_n = n;
  return s;
}

// Time limits and reward thresholds: gymnasium/envs/__init__.py's registrations. Step
// reward ranges: the documentation of each environment (Gymnasium 1.x); LunarLander's and
// BipedalWalker's shaping rewards have no documented range, so they get none (replay then
// assumes kDefaultMaxAbsStepReward).
std::vector<EnvSpec> make_specs() {
  return {
      // pendulum.py: high = [1, 1, max_speed = 8]; action Box(-max_torque = -2, 2). Its docs:
      // "the minimum reward that can be obtained is -(pi^2 + 0.1 * 8^2 + 0.001 * 2^2) =
      // -16.2736044, while the maximum reward is zero".
      {"Pendulum-v1", box({-1.0f, -1.0f, -8.0f}, {1.0f, 1.0f, 8.0f}), box({-2.0f}, {2.0f}), 200, std::nullopt,
       RewardRange{-16.2736044, 0.0}},
      // continuous_mountain_car.py: low_state/high_state = [min_position, -max_speed] and
      // [max_position, max_speed] = [-1.2, -0.07], [0.6, 0.07]; action Box(-1, 1). Its docs:
      // "a negative reward of -0.1 * action^2 is received at each timestep" and "+100 is
      // added" on reaching the goal.
      {"MountainCarContinuous-v0", box({f32(-1.2), f32(-0.07)}, {f32(0.6), f32(0.07)}), box({-1.0f}, {1.0f}), 999, 90.0,
       RewardRange{-0.1, 100.0}},
      // lunar_lander.py (v3): low/high as float32 arrays; continuous action Box(-1, +1, (2,)).
      {"LunarLanderContinuous-v3",
       box({-2.5f, -2.5f, -10.0f, -10.0f, -2 * kPi, -10.0f, -0.0f, -0.0f},
           {2.5f, 2.5f, 10.0f, 10.0f, 2 * kPi, 10.0f, 1.0f, 1.0f}),
       box({-1.0f, -1.0f}, {1.0f, 1.0f}), 1000, 200.0, std::nullopt},
      {"BipedalWalker-v3", bipedal_walker_observation(), box({-1.0f, -1.0f, -1.0f, -1.0f}, {1.0f, 1.0f, 1.0f, 1.0f}),
       1600, 300.0, std::nullopt},
      {"BipedalWalkerHardcore-v3", bipedal_walker_observation(),
       box({-1.0f, -1.0f, -1.0f, -1.0f}, {1.0f, 1.0f, 1.0f, 1.0f}), 2000, 300.0, std::nullopt},
      // car_racing.py: continuous actions Box([-1, 0, 0], [+1, +1, +1]) (steer, gas, brake);
      // registered with max_episode_steps=1000, reward_threshold=900. A step pays -0.1, or
      // -100 on leaving the playfield, plus 1000/N per new tile (at most every tile: 1000).
      {"CarRacing-v3", car_racing_observation(), box({-1.0f, 0.0f, 0.0f}, {1.0f, 1.0f, 1.0f}), 1000, 900.0,
       RewardRange{-100.0, 1000.0}},
      // gym.make("CarRacing-v3", continuous=False): Discrete(5), the same task.
      {"CarRacingDiscrete-v3", car_racing_observation(), discrete(5), 1000, 900.0, RewardRange{-100.0, 1000.0}},
  };
}

}  // namespace

std::span<const EnvSpec> env_specs() {
  static const std::vector<EnvSpec> specs = make_specs();  // immutable once made
  return specs;
}

const EnvSpec& env_spec(std::string_view id) {
  for (const EnvSpec& spec : env_specs()) {
    if (spec.id == id) return spec;
  }
  std::string known;
  for (const EnvSpec& spec : env_specs()) known += (known.empty() ? "" : ", ") + spec.id;
  throw std::invalid_argument("unknown environment '" + std::string(id) + "'; known: " + known);
}

double max_abs_step_reward(const EnvSpec& spec) {
  if (!spec.step_reward) return kDefaultMaxAbsStepReward;
  return std::max(std::abs(spec.step_reward->low), std::abs(spec.step_reward->high));
}

std::vector<std::string> env_ids() {
  std::vector<std::string> ids;
  for (const EnvSpec& spec : env_specs()) ids.push_back(spec.id);
  return ids;
}

}  // namespace polyak
