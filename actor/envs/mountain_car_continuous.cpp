#include "actor/envs/mountain_car_continuous.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>

#include "actor/render/canvas.h"

namespace polyak {
namespace {

// Continuous_MountainCarEnv.__init__ (Gymnasium 1.x), goal_velocity defaults to 0.
constexpr double kMinAction = -1.0;
constexpr double kMaxAction = 1.0;
constexpr double kMinPosition = -1.2;
constexpr double kMaxPosition = 0.6;
constexpr double kMaxSpeed = 0.07;
constexpr double kGoalPosition = 0.45;
constexpr double kGoalVelocity = 0.0;
constexpr double kPower = 0.0015;
// Continuous_MountainCarEnv.reset: position ~ U(-0.6, -0.4).
constexpr double kResetLow = -0.6;
constexpr double kResetHigh = -0.4;

// self.state = np.array([position, velocity], dtype=np.float32).
double round_to_float32(double x) { return static_cast<double>(static_cast<float>(x)); }

}  // namespace

MountainCarContinuous::MountainCarContinuous() = default;

void MountainCarContinuous::write_observation(std::span<float> obs) const {
  obs[0] = static_cast<float>(position_);
  obs[1] = static_cast<float>(velocity_);
}

void MountainCarContinuous::reset(std::optional<uint64_t> seed, std::span<float> obs) {
  check_span_size(id(), "observation", obs.size(), 2);
  if (seed) rng_ = np::Generator(*seed);
  position_ = rng_.uniform(kResetLow, kResetHigh);  // float64, as np_random.uniform returns
  velocity_ = 0.0;
  elapsed_steps_ = 0;
  started_ = true;
  write_observation(obs);
}

void MountainCarContinuous::set_state(std::span<const double> state, std::span<float> obs) {
  if (state.size() != 2) {
    throw std::invalid_argument("MountainCarContinuous-v0: state has " +
                                std::to_string(state.size()) +
                                " values, expected 2 (position, velocity)");
  }
  check_span_size(id(), "observation", obs.size(), 2);
  position_ = state[0];
  velocity_ = state[1];
  elapsed_steps_ = 0;
  started_ = true;
  write_observation(obs);
}

StepResult MountainCarContinuous::step(std::span<const float> action, std::span<float> obs) {
  if (!started_) throw std::logic_error("MountainCarContinuous-v0: step() before reset()");
  check_span_size(id(), "action", action.size(), 1);
  check_span_size(id(), "observation", obs.size(), 2);

  // Continuous_MountainCarEnv.step, line by line, in float64 (NumPy 1.24 promotes the float32
  // action and state to float64 in these scalar expressions).
  const double a = static_cast<double>(action[0]);
  double position = position_;
  double velocity = velocity_;
  const double force = std::min(std::max(a, kMinAction), kMaxAction);

  velocity += force * kPower - 0.0025 * std::cos(3 * position);
  if (velocity > kMaxSpeed) velocity = kMaxSpeed;
  if (velocity < -kMaxSpeed) velocity = -kMaxSpeed;
  position += velocity;
  if (position > kMaxPosition) position = kMaxPosition;
  if (position < kMinPosition) position = kMinPosition;
  if (position == kMinPosition && velocity < 0) velocity = 0;

  const bool terminated = position >= kGoalPosition && velocity >= kGoalVelocity;
  double reward = terminated ? 100.0 : 0.0;
  reward -= (a * a) * 0.1;  // math.pow(action[0], 2) * 0.1: the unclipped action

  position_ = round_to_float32(position);
  velocity_ = round_to_float32(velocity);
  write_observation(obs);

  StepResult result;
  result.reward = reward;
  result.terminated = terminated;
  // TimeLimit wrapper: truncated = elapsed_steps >= max_episode_steps, even if terminated.
  ++elapsed_steps_;
  result.truncated = elapsed_steps_ >= max_episode_steps();
  return result;
}

void MountainCarContinuous::render(Canvas& canvas) const {
  // Continuous_MountainCarEnv.render (Gymnasium 1.x), on a 600-pixel-wide screen with
  // scale = 600 / (max_position - min_position): the hill _height(x) = sin(3x) * 0.45 + 0.55
  // through 100 points, a black 40x20-pixel car 10 pixels above it rotated by cos(3 pos)
  // radians, grey (128, 128, 128) wheels of int(20 / 2.5) pixels at +-10 pixels along its
  // bottom edge, and at the goal a 50-pixel black pole with a (204, 204, 0) pennant. Sizes
  // given in Gymnasium's pixels are converted to world units, so any canvas width fits.
  constexpr double kWorldWidth = kMaxPosition - kMinPosition;
  constexpr double kPixel = kWorldWidth / 600;  // one of Gymnasium's pixels, in world units
  constexpr Rgb kBlack{0, 0, 0};
  constexpr Rgb kWheel{128, 128, 128};
  constexpr Rgb kPennant{204, 204, 0};
  const auto height = [](double x) { return std::sin(3 * x) * 0.45 + 0.55; };

  canvas.set_view(kMinPosition, 0, canvas.width() / kWorldWidth);
  canvas.clear({255, 255, 255});
  const double line_px = std::max(1.0, canvas.width() / 600.0);

  std::array<Point, 100> hill;  // np.linspace(min_position, max_position, 100)
  for (std::size_t i = 0; i < hill.size(); ++i) {
    const double x = kMinPosition + kWorldWidth * static_cast<double>(i) / (hill.size() - 1);
    hill[i] = {x, height(x)};
  }
  canvas.draw_polyline(hill, kBlack, line_px);

  const double pos = position_;
  const double angle = std::cos(3 * pos);
  const double c = std::cos(angle), s = std::sin(angle);
  const double clearance = 10 * kPixel;
  // A point given in car pixels (x along the car, y up from its bottom edge) in the world.
  const auto car_point = [&](double x, double y) {
    return Point{pos + (x * c - y * s) * kPixel, height(pos) + clearance + (x * s + y * c) * kPixel};
  };
  constexpr double kCarWidth = 40, kCarHeight = 20;
  const std::array<Point, 4> body{car_point(-kCarWidth / 2, 0), car_point(-kCarWidth / 2, kCarHeight),
                                  car_point(kCarWidth / 2, kCarHeight), car_point(kCarWidth / 2, 0)};
  canvas.fill_polygon(body, kBlack);
  const double wheel_radius = std::floor(kCarHeight / 2.5) * kPixel;
  canvas.fill_circle(car_point(kCarWidth / 4, 0), wheel_radius, kWheel);
  canvas.fill_circle(car_point(-kCarWidth / 4, 0), wheel_radius, kWheel);

  const double flag_x = kGoalPosition;
  const double flag_y1 = height(kGoalPosition);
  const double flag_y2 = flag_y1 + 50 * kPixel;
  canvas.draw_line({flag_x, flag_y1}, {flag_x, flag_y2}, kBlack, line_px);
  const std::array<Point, 3> pennant{Point{flag_x, flag_y2}, Point{flag_x, flag_y2 - 10 * kPixel},
                                     Point{flag_x + 25 * kPixel, flag_y2 - 5 * kPixel}};
  canvas.fill_polygon(pennant, kPennant);
}

}  // namespace polyak
