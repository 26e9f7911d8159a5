// CarRacing-v3, a port of Gymnasium 1.4.0's gymnasium/envs/box2d/car_racing.py (registered
// in gymnasium/envs/__init__.py with max_episode_steps=1000, reward_threshold=900) on Box2D
// 2.4.1, with its 96 x 96 pixel observation drawn as Gymnasium draws it.
//
// Each episode builds a random closed track (actor/envs/car_racing_track.h) of road tiles,
// static sensor bodies, and puts the car (actor/envs/car_dynamics.h) at rest on its first
// point. A step applies the controls, steps the car and then the world by 1/50 s (velocity
// and position iterations 180 and 60, as Gymnasium) and draws the observation. Reward: -0.1
// a step, +1000/N the first time any wheel touches each of the N tiles (the tiles the car
// touches on reset's internal step count towards the first step's reward, as in Gymnasium).
// An episode terminates when every tile was visited, or with a reward of -100 when the hull
// leaves the playfield (|x| or |y| > 2000/6); it is truncated after 1000 steps.
//
// lap_complete_percent, as Gymnasium actually behaves (its issue #1269): the check "tile 0
// reached with more than lap_complete_percent of the tiles visited" runs only when tile 0
// is visited for the first time, which happens on reset (the car starts on it), so it never
// ends an episode; only visiting every tile does. Reproduced, not fixed.
//
// Actions. Continuous (default): Box([-1, 0, 0], [1, 1, 1]) = steer (-1 left .. +1 right),
// gas, brake, passed on unclipped as Gymnasium does (the car clips gas to [0, 1]; steer and
// brake act as given; brake >= 0.9 locks the wheels). Discrete (continuous = false):
// Discrete(5) = nothing, right, left, gas, brake, i.e. steer -0.6 / +0.6, gas 0.2, brake
// 0.8; the action is one value holding the index.
//
// Observation: 96 x 96 x 3 uint8, row-major (height, width, channel), the frame Gymnasium
// draws in "state_pixels" mode, by area coverage (or exactly, with exact_pixels). Through the float interface of
// Env every element is the byte's value as a float (0..255); pixels() has the bytes.
//
// Randomness: np.random.default_rng(seed) as Gymnasium seeds it (common/numpy_random.h);
// reset(seed) draws the domain-randomised colours (if enabled) and then the track attempts
// in Gymnasium's order, so a seed gives Gymnasium's track bit for bit.
#pragma once

#include <array>
#include <cstdint>
#include <memory>
#include <optional>
#include <span>
#include <vector>

#include "actor/envs/car_dynamics.h"
#include "actor/envs/car_racing_track.h"
#include "actor/envs/env.h"
#include "common/numpy_random.h"

class b2World;
class b2Body;

namespace polyak {

class CarRacingView;

// CarRacing.__init__'s keyword arguments (Gymnasium 1.4.0), with their defaults.
struct CarRacingOptions {
  double lap_complete_percent = 0.95;
  bool domain_randomize = false;  // background, grass and road colours drawn on every reset
  bool continuous = true;
  // Not Gymnasium's: the observation drawn at 1000 x 800 with pygame's rules and smooth-scaled,
  // Gymnasium's pixels exactly, instead of by area coverage at 96 x 96 (the default: within
  // a fraction of a grey level of it on average, some 10 times faster a step; see
  // actor/envs/car_racing_view.h).
  bool exact_pixels = false;
};

class CarRacing final : public Env {
 public:
  static constexpr int kStateW = 96, kStateH = 96;          // STATE_W, STATE_H
  static constexpr int kVideoW = 600, kVideoH = 400;        // VIDEO_W, VIDEO_H
  static constexpr int kWindowW = 1000, kWindowH = 800;     // WINDOW_W, WINDOW_H
  static constexpr int kFps = 50;                           // FPS
  static constexpr int kObservationSize = kStateW * kStateH * 3;

  // Throws std::invalid_argument for a non-finite lap_complete_percent.
  explicit CarRacing(CarRacingOptions options = {});
  ~CarRacing() override;
  CarRacing(const CarRacing&) = delete;
  CarRacing& operator=(const CarRacing&) = delete;

  const EnvSpec& spec() const override { return *spec_; }

  // Gymnasium's reset: reseeds (with a seed), draws new colours if domain_randomize, builds a
  // track (retrying until one closes), places the car, takes the internal step without an
  // action and writes its observation. Allocates (a new world and track).
  void reset(std::optional<uint64_t> seed, std::span<float> obs) override;
  // Like reset; Gymnasium's options={"randomize": False} keeps the colours of the previous
  // episode (only with domain_randomize, as Gymnasium asserts: std::logic_error otherwise).
  void reset(std::optional<uint64_t> seed, bool randomize_colors, std::span<float> obs);
  // Throws std::logic_error before the first reset, std::invalid_argument on spans of the
  // wrong size, a non-finite continuous action or a discrete action that is not an integer
  // in [0, 5) (Gymnasium's InvalidAction).
  StepResult step(std::span<const float> action, std::span<float> obs) override;
  // The same, with the observation as its bytes.
  void reset_bytes(std::optional<uint64_t> seed, std::span<uint8_t> obs) override;
  StepResult step_bytes(std::span<const float> action, std::span<uint8_t> obs) override;
  // Not supported (the state is the whole Box2D world and the track): throws
  // std::invalid_argument saying so; state_names() is empty.
  void set_state(std::span<const double> state, std::span<float> obs) override;
  std::vector<std::string> state_names() const override { return {}; }

  // The human view: Gymnasium's "rgb_array" frame (600 x 400, skid marks drawn).
  std::array<int, 2> frame_size() const override { return {kVideoW, kVideoH}; }
  int render_fps() const override { return kFps; }
  void render(Canvas& canvas) const override;

  // The observation of the latest reset or step: kObservationSize bytes, (96, 96, 3).
  std::span<const uint8_t> pixels() const { return pixels_; }

  const CarRacingOptions& options() const { return options_; }
  const Track& track() const { return track_; }
  int track_attempts() const { return track_attempts_; }
  const Car& car() const { return *car_; }
  // Tile colours as they are drawn now (a contact repaints a tile in road_color()).
  const std::vector<Rgbd>& tile_colors() const { return tile_color_; }
  const Rgbd& road_color() const { return road_color_; }
  const Rgbd& bg_color() const { return bg_color_; }
  const Rgbd& grass_color() const { return grass_color_; }
  bool tile_visited(int i) const { return tile_visited_.at(static_cast<std::size_t>(i)); }
  int tile_visited_count() const { return tile_visited_count_; }
  // Gymnasium's self.reward (the running return, tile rewards and -0.1 per step) and self.t.
  double total_reward() const { return reward_; }
  double time() const { return t_; }
  bool new_lap() const { return new_lap_; }
  int elapsed_steps() const { return elapsed_steps_; }
  // The last step ended by finishing the lap (info["lap_finished"]): true or false when it
  // terminated, empty otherwise.
  std::optional<bool> lap_finished() const { return lap_finished_; }

 private:
  class FrictionDetector;
  struct BodyTag;

  void init_colors();
  void reinit_colors();
  void build_world();
  // CarRacing.step with the internal reset step (no action) when `action` is empty.
  // reset and step without writing an observation (pixels_ has it).
  void start_episode(std::optional<uint64_t> seed, bool randomize_colors);
  StepResult step_episode(std::span<const float> action);
  StepResult advance(std::span<const float> action);
  void write_observation(std::span<float> obs);

  CarRacingOptions options_;
  const EnvSpec* spec_;
  np::Generator rng_{0};  // Gymnasium's np_random; until reset(seed) it is the stream of seed 0

  Rgbd road_color_{}, bg_color_{}, grass_color_{};
  Track track_;
  int track_attempts_ = 0;
  std::vector<Rgbd> tile_color_;
  std::vector<char> tile_visited_;
  int tile_visited_count_ = 0;
  double reward_ = 0, prev_reward_ = 0, t_ = 0;
  bool new_lap_ = false;
  int elapsed_steps_ = 0;
  std::optional<bool> lap_finished_;

  std::unique_ptr<FrictionDetector> detector_;
  std::unique_ptr<b2World> world_;
  std::vector<BodyTag> tags_;  // user data of the tile and wheel bodies (stable addresses)
  std::unique_ptr<Car> car_;

  std::unique_ptr<CarRacingView> view_;
  std::vector<uint8_t> pixels_;
};

}  // namespace polyak
