#include "actor/envs/pendulum.h"

#include <algorithm>
#include <cmath>
#include <numbers>
#include <stdexcept>

#include "actor/render/canvas.h"

namespace polyak {
namespace {

// PendulumEnv.__init__ (Gymnasium 1.x): g defaults to 10.0.
constexpr double kG = 10.0;
constexpr double kM = 1.0;
constexpr double kL = 1.0;
constexpr double kDt = 0.05;
constexpr double kMaxSpeed = 8.0;
constexpr double kMaxTorque = 2.0;
// PendulumEnv.reset: DEFAULT_X = np.pi, DEFAULT_Y = 1.0, state ~ U(-high, high).
constexpr double kResetTheta = std::numbers::pi;
constexpr double kResetThetaDot = 1.0;

// pendulum.py: angle_normalize(x) = ((x + np.pi) % (2 * np.pi)) - np.pi. NumPy's float % is
// the floored modulo (result has the sign of the divisor), computed as fmod then adjusted,
// exactly as npy_divmod does it.
double angle_normalize(double x) {
  constexpr double kTwoPi = 2 * std::numbers::pi;
  double mod = std::fmod(x + std::numbers::pi, kTwoPi);
  if (mod != 0.0) {
    if ((mod < 0.0) != (kTwoPi < 0.0)) mod += kTwoPi;
  } else {
    mod = std::copysign(0.0, kTwoPi);
  }
  return mod - std::numbers::pi;
}

}  // namespace

Pendulum::Pendulum() = default;

void Pendulum::write_observation(std::span<float> obs) const {
  // PendulumEnv._get_obs: np.array([cos(theta), sin(theta), thetadot], dtype=np.float32).
  obs[0] = static_cast<float>(std::cos(theta_));
  obs[1] = static_cast<float>(std::sin(theta_));
  obs[2] = static_cast<float>(theta_dot_);
}

void Pendulum::reset(std::optional<uint64_t> seed, std::span<float> obs) {
  check_span_size(id(), "observation", obs.size(), 3);
  if (seed) rng_ = np::Generator(*seed);
  theta_ = rng_.uniform(-kResetTheta, kResetTheta);
  theta_dot_ = rng_.uniform(-kResetThetaDot, kResetThetaDot);
  elapsed_steps_ = 0;
  started_ = true;
  write_observation(obs);
}

void Pendulum::set_state(std::span<const double> state, std::span<float> obs) {
  if (state.size() != 2) {
    throw std::invalid_argument("Pendulum-v1: state has " + std::to_string(state.size()) +
                                " values, expected 2 (theta, theta_dot)");
  }
  check_span_size(id(), "observation", obs.size(), 3);
  theta_ = state[0];
  theta_dot_ = state[1];
  elapsed_steps_ = 0;
  started_ = true;
  write_observation(obs);
}

StepResult Pendulum::step(std::span<const float> action, std::span<float> obs) {
  if (!started_) throw std::logic_error("Pendulum-v1: step() before reset()");
  check_span_size(id(), "action", action.size(), 1);
  check_span_size(id(), "observation", obs.size(), 3);

  // PendulumEnv.step, line by line. u = np.clip(u, -max_torque, max_torque)[0].
  const double th = theta_;
  const double thdot = theta_dot_;
  const double u = std::clamp(static_cast<double>(action[0]), -kMaxTorque, kMaxTorque);

  const double norm_th = angle_normalize(th);
  const double costs = norm_th * norm_th + 0.1 * (thdot * thdot) + 0.001 * (u * u);

  double newthdot =
      thdot + (3 * kG / (2 * kL) * std::sin(th) + 3.0 / (kM * kL * kL) * u) * kDt;
  newthdot = std::clamp(newthdot, -kMaxSpeed, kMaxSpeed);
  const double newth = th + newthdot * kDt;

  theta_ = newth;
  theta_dot_ = newthdot;
  write_observation(obs);

  StepResult result;
  result.reward = -costs;
  result.terminated = false;  // Pendulum never terminates
  // TimeLimit wrapper: truncated = elapsed_steps >= max_episode_steps.
  ++elapsed_steps_;
  result.truncated = elapsed_steps_ >= max_episode_steps();
  return result;
}

void Pendulum::render(Canvas& canvas) const {
  // PendulumEnv.render (Gymnasium 1.x): bound = 2.2, scale = screen_dim / (2 * bound), the
  // pivot at the centre; rod_length = 1 * scale, rod_width = 0.2 * scale, colour (204, 77, 77);
  // end discs of int(rod_width / 2) pixels; black axle of int(0.05 * scale) pixels. The rod
  // points along theta + pi/2, and the surface is flipped at the end, so y is up.
  constexpr double kBound = 2.2;
  constexpr Rgb kRod{204, 77, 77};
  constexpr Rgb kAxle{0, 0, 0};
  const double scale = canvas.width() / (2 * kBound);
  canvas.set_view(-kBound, -canvas.height() / (2 * scale), scale);
  canvas.clear({255, 255, 255});

  const double angle = theta_ + std::numbers::pi / 2;
  const Point along{std::cos(angle), std::sin(angle)};
  const Point across{-along[1], along[0]};
  const auto rod_point = [&](double x, double y) {
    return Point{x * along[0] + y * across[0], x * along[1] + y * across[1]};
  };
  constexpr double kLength = 1.0, kHalfWidth = 0.1;
  const std::array<Point, 4> rod{rod_point(0, -kHalfWidth), rod_point(0, kHalfWidth),
                                 rod_point(kLength, kHalfWidth), rod_point(kLength, -kHalfWidth)};
  canvas.fill_polygon(rod, kRod);
  // gfxdraw takes integer radii: int(...) pixels, converted back to world units.
  const double end_radius = std::floor(kHalfWidth * scale) / scale;
  canvas.fill_circle({0, 0}, end_radius, kRod);
  canvas.fill_circle(rod_point(kLength, 0), end_radius, kRod);
  canvas.fill_circle({0, 0}, std::floor(0.05 * scale) / scale, kAxle);
}

}  // namespace polyak
