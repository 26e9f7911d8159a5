// LunarLanderContinuous-v3, a port of Gymnasium 1.x's LunarLander with continuous=True
// (gymnasium/envs/box2d/lunar_lander.py, registered in gymnasium/envs/__init__.py with
// max_episode_steps=1000), on Box2D 2.4.1 instead of pybox2d's Box2D 2.3.
//
// A lander starts at the top centre of a 20 x 13.3 world (600 x 400 pixels at 30 pixels per
// unit) with a random push, above random terrain with a flat helipad in the middle. Each step
// fires the main engine and/or one side engine as impulses at dispersed points, advances the
// world by 1/50 s and rewards progress of the shaping
//   -100 * |position| - 100 * |velocity| - 100 * |angle| + 10 * leg0 + 10 * leg1
// (observation units) minus fuel (0.30 per unit of main throttle, 0.03 per unit of side
// throttle). An episode ends terminated with -100 when the body touches the ground or
// |x| >= 1, with +100 when the lander has come to rest (Box2D put it to sleep), truncated
// after 1000 steps.
//
// Actions: Box [-1, 1]^2, clipped. a0 <= 0: main engine off; else throttle (a0 + 1) / 2 in
// [0.5, 1]. |a1| <= 0.5: side engines off; else the engine on side sign(a1) at throttle
// |a1| in [0.5, 1].
// Observation (float32): x, y relative to the helipad, vx, vy (scaled to the viewport),
// angle, 20 * angular velocity / FPS, leg contacts {0, 1}; bounds
// [-2.5, -2.5, -10, -10, -2pi, -10, 0, 0] .. [2.5, 2.5, 10, 10, 2pi, 10, 1, 1] (v3).
//
// Randomness (terrain, initial push, engine dispersion, wind offsets) is drawn as Gymnasium
// draws it: from NumPy's default_rng(seed) (common/numpy_random.h), in Gymnasium's order, so
// reset(seed) builds Gymnasium's terrain for that seed bit for bit and pushes the lander
// with Gymnasium's force (tests/actor/envs/lunar_lander_test.cpp, against Gymnasium 1.4.0's
// own resets). The physics runs on Box2D 2.4, so trajectories part later. reset(seed)
// builds a fresh world, so an episode is a function of its seed bit for bit.
//
// Particles: Gymnasium 1.x creates the exhaust particles only when rendering ("particles are
// just a decoration, with no impact on the physics"); they are bodies that collide only with
// the ground (categoryBits 0x0100, maskBits 0x001) while the lander and legs collide only
// with the ground too (maskBits 0x001), and contacts with the static ground never join the
// lander's island. So they change neither the lander's motion, nor the contact flags, nor
// its sleep: they are omitted here, from physics and from render().
#pragma once

#include <array>
#include <cstdint>
#include <memory>

#include "actor/envs/env.h"
#include "common/numpy_random.h"

class b2World;
class b2Body;

namespace polyak {

// LunarLander.__init__'s keyword arguments (Gymnasium 1.x), with their defaults.
struct LunarLanderOptions {
  double gravity = -10.0;         // must be in (-12, 0)
  bool enable_wind = false;
  double wind_power = 15.0;       // recommended [0, 20] (a warning outside)
  double turbulence_power = 1.5;  // recommended [0, 2] (a warning outside)
};

class LunarLanderContinuous final : public Env {
 public:
  static constexpr int kChunks = 11;  // lunar_lander.py reset: CHUNKS = 11

  // Validates as Gymnasium does: throws std::invalid_argument unless -12 < gravity < 0
  // (Gymnasium's assert); logs a warning when wind_power is outside [0, 20] or
  // turbulence_power outside [0, 2] (Gymnasium's gym.logger.warn). Also throws on a
  // non-finite wind_power or turbulence_power, which Gymnasium lets through to Box2D.
  explicit LunarLanderContinuous(LunarLanderOptions options = {});
  ~LunarLanderContinuous() override;
  LunarLanderContinuous(const LunarLanderContinuous&) = delete;
  LunarLanderContinuous& operator=(const LunarLanderContinuous&) = delete;

  const EnvSpec& spec() const override { return spec_; }

  // Builds a new world (terrain, lander, legs), pushes the lander and, as Gymnasium's reset
  // does, takes one internal step with action (0, 0) whose observation is returned; that
  // step does not count towards the time limit. Allocates (a new b2World).
  void reset(std::optional<uint64_t> seed, std::span<float> obs) override;
  // Allocation-free apart from Box2D's block allocator, which takes a chunk from the heap
  // the first time a contact of a kind is made in an episode. Throws std::logic_error
  // before the first reset and std::invalid_argument on spans of the wrong size.
  StepResult step(std::span<const float> action, std::span<float> obs) override;
  // Not supported: the physical state is the whole Box2D world (terrain, three bodies, two
  // joints with their warm-started impulses, contacts, sleep timers), which no short vector
  // describes. Always throws std::invalid_argument saying so; state_names() is empty.
  void set_state(std::span<const double> state, std::span<float> obs) override;
  std::vector<std::string> state_names() const override { return {}; }

  std::array<int, 2> frame_size() const override { return {600, 400}; }  // VIEWPORT_W/H
  int render_fps() const override { return 50; }  // lunar_lander.py: metadata render_fps = FPS
  // Gymnasium's render() without particles: white ground under a black sky, the lander and
  // legs filled with colour1 and outlined with colour2, the helipad flag poles and flags.
  // Scales to canvas.width() (frame_size() is the reference). Allocates nothing.
  void render(Canvas& canvas) const override;

  const LunarLanderOptions& options() const { return options_; }
  // Gymnasium's prev_shaping: the shaping of the latest step (of the reset's internal step
  // right after reset). A step's reward, unless terminal, is
  //   shaping() - previous shaping() - 0.30 * main_power() - 0.03 * side_power().
  double shaping() const { return prev_shaping_; }
  // Throttles of the latest step: m_power (0 or [0.5, 1]) and s_power (0 or [0.5, 1]).
  double main_power() const { return main_power_; }
  double side_power() const { return side_power_; }
  // Steps since the last reset (Gymnasium's TimeLimit._elapsed_steps).
  int elapsed_steps() const { return elapsed_steps_; }
  // The lander body has touched the ground (Gymnasium's game_over).
  bool game_over() const { return game_over_; }
  bool lander_awake() const;
  bool leg_contact(int leg) const { return leg_contact_.at(static_cast<std::size_t>(leg)); }
  // Terrain heights at the chunk x positions (Gymnasium's smooth_y), world units.
  const std::array<double, kChunks>& terrain_y() const { return smooth_y_; }
  // Gymnasium's wind_idx and torque_idx: with enable_wind, drawn by reset after the push and
  // advanced by every step.
  int64_t wind_idx() const { return wind_idx_; }
  int64_t torque_idx() const { return torque_idx_; }

 private:
  class ContactDetector;
  struct Engines {
    double main_power = 0.0;
    double side_power = 0.0;
  };

  // The parts of LunarLander.reset, in its order of random draws and Box2D calls: terrain
  // heights (chunk_x_, smooth_y_, the helipad), the moon's edges, the lander body, its
  // initial push and wind offsets, the legs and their joints.
  void generate_terrain();
  void create_moon();
  void create_lander();
  void push_lander();
  void create_legs();
  // LunarLander.step without the TimeLimit wrapper.
  StepResult advance(double main, double lateral, std::span<float> obs);
  void apply_wind();
  Engines fire_engines(double main, double lateral);

  LunarLanderOptions options_;
  const EnvSpec& spec_ = env_spec("LunarLanderContinuous-v3");
  np::Generator rng_{0};  // Gymnasium's np_random; until reset(seed) it is the stream of seed 0

  // The world of the current episode, rebuilt on every reset (as Gymnasium does since v3,
  // issue #728). The detector outlives every world it is registered with.
  std::unique_ptr<ContactDetector> contact_detector_;
  std::unique_ptr<b2World> world_;
  b2Body* moon_ = nullptr;
  b2Body* lander_ = nullptr;
  std::array<b2Body*, 2> legs_{};
  std::array<bool, 2> leg_contact_{};  // leg.ground_contact
  bool game_over_ = false;

  std::array<double, kChunks> chunk_x_{};
  std::array<double, kChunks> smooth_y_{};
  double helipad_x1_ = 0.0, helipad_x2_ = 0.0, helipad_y_ = 0.0;
  int64_t wind_idx_ = 0, torque_idx_ = 0;

  bool has_prev_shaping_ = false;  // prev_shaping is None
  double prev_shaping_ = 0.0;
  double main_power_ = 0.0, side_power_ = 0.0;
  int elapsed_steps_ = 0;
};

}  // namespace polyak
