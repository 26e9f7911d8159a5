// BipedalWalker-v3 and BipedalWalkerHardcore-v3, a port of Gymnasium 1.x
// (gymnasium/envs/box2d/bipedal_walker.py, registered in gymnasium/envs/__init__.py with
// max_episode_steps=1600, and with hardcore=True and max_episode_steps=2000) onto Box2D 2.4.1.
//
// A hull on two legs (upper and lower part each, joined by motorised revolute joints at the
// hips and knees) walks over a random terrain of 200 steps of 14/30 m. An action of 4 values
// drives hip 0, knee 0, hip 1, knee 1: motorSpeed = SPEED * sign(a), maxMotorTorque =
// 80 * clip(|a|, 0, 1). The reward is the change of shaping = 130 * x / 30 - 5 * |hull angle|
// minus 0.028 * clip(|a_i|, 0, 1) per motor; touching the ground with the hull (or x < 0)
// gives -100 and terminates, reaching x > 190 steps terminates (success). Hardcore terrain
// adds stumps, stairs and pits between grass stretches.
//
// Observation (24 float32): hull angle, 2 * angular velocity / 50, 0.3 * vx * 20 / 50,
// 0.3 * vy * (40/3) / 50; per leg: hip angle, hip speed / 4, knee angle + 1, knee speed / 6,
// lower-leg ground contact (1 or 0); then 10 lidar fractions (1 = nothing within 160/30 m).
// Bounds exactly as Gymnasium's observation_space.
//
// Randomness (terrain, clouds, the initial push on the hull) is drawn as Gymnasium draws it:
// from NumPy's default_rng(seed) (common/numpy_random.h), in Gymnasium's order, so reset(seed)
// builds Gymnasium's terrain for that seed bit for bit (tests/actor/envs/bipedal_walker_test.cpp,
// against Gymnasium 1.4.0's own resets of both variants). The physics runs on Box2D 2.4.
// Each reset builds a new b2World, so reset(seed) fully determines the episode bit for bit
// (Gymnasium reuses one world, whose broad-phase history can change contact order and hence
// rounding from one episode to the next). As in Gymnasium, reset() itself takes one physics
// step with zero action, which the time limit does not count.
//
// Arithmetic as Gymnasium with NumPy 1.x: observation and reward terms are float64 from
// Box2D's float32 values; the observation is then rounded to float32.
#pragma once

#include <array>
#include <cstdint>
#include <memory>
#include <span>
#include <vector>

#include "actor/envs/env.h"
#include "common/numpy_random.h"

class b2Body;
class b2RevoluteJoint;

namespace polyak {

class BipedalWalker final : public Env {
 public:
  // What the terrain generator was doing at one terrain step (Gymnasium's `state`).
  enum class TerrainKind : uint8_t { kGrass, kStump, kStairs, kPit };
  static constexpr int kTerrainLength = 200;  // bipedal_walker.py: TERRAIN_LENGTH (steps)

  // hardcore = false: BipedalWalker-v3; true: BipedalWalkerHardcore-v3.
  explicit BipedalWalker(bool hardcore = false);
  ~BipedalWalker() override;
  // A resource: the Box2D world and its contact listener point back at this object.
  BipedalWalker(const BipedalWalker&) = delete;
  BipedalWalker& operator=(const BipedalWalker&) = delete;

  const EnvSpec& spec() const override { return spec_; }
  // Gymnasium's registrations: 1600 (v3), 2000 (hardcore).

  // Builds a new world, terrain and walker (allocates), pushes the hull with a random
  // horizontal force and takes Gymnasium's zero-action step.
  void reset(std::optional<uint64_t> seed, std::span<float> obs) override;
  // Allocates nothing: Box2D's pooled allocators are filled by reset's step (over 100
  // random episodes of each variant no step allocated; a step needing more contact blocks
  // than any before it in the episode could take one). Actions are used as Gymnasium uses them:
  // the sign sets the motor speed, |a| clipped to [0, 1] the torque. Throws std::logic_error
  // before the first reset and std::invalid_argument on spans of the wrong size.
  StepResult step(std::span<const float> action, std::span<float> obs) override;
  // Always throws std::invalid_argument: the physical state (terrain, five bodies and their
  // contacts) is not settable from a list of numbers; use reset(seed).
  void set_state(std::span<const double> state, std::span<float> obs) override;
  std::vector<std::string> state_names() const override { return {}; }

  // Gymnasium's render(): sky, clouds, terrain, one lidar ray (Gymnasium sweeps them, one
  // per frame: ray (t + 1) % 100 after step t, rays 0..9 then 9..0, none in the other 80
  // frames), terrain edges and obstacles, legs, hull and the start flag, in a 20 x 13.3 m
  // window that follows the hull. Draws to fit canvas.width(); allocates nothing.
  std::array<int, 2> frame_size() const override { return {600, 400}; }
  int render_fps() const override { return 50; }  // bipedal_walker.py: metadata render_fps = FPS
  void render(Canvas& canvas) const override;

  // Inspection, valid after reset.
  bool hardcore() const { return hardcore_; }
  std::array<double, 2> hull_position() const;  // metres
  double hull_angle() const;                    // radians
  // Shaping after the last step (reset's step included) and the torque cost of the last
  // step (sum over motors of 0.00035 * 80 * clip(|a|, 0, 1)): reward = shaping - previous
  // shaping - torque cost, unless the walker fell (-100).
  double shaping() const { return prev_shaping_; }
  double torque_cost() const { return torque_cost_; }
  bool game_over() const { return game_over_; }  // the hull touched the ground
  std::array<bool, 2> leg_contacts() const { return {ground_contact_[1], ground_contact_[3]}; }
  int elapsed_steps() const { return elapsed_steps_; }
  // Per terrain step: what generated it, and the ground height at its left end (metres).
  std::span<const TerrainKind> terrain_kinds() const { return terrain_kinds_; }
  std::span<const double> terrain_y() const { return terrain_y_; }

 private:
  struct Physics;  // the b2World, its contact listener and the lidar callbacks
  struct Cloud {
    std::array<std::array<double, 2>, 5> points;
    double x1, x2;  // horizontal extent
  };
  struct TerrainBody {  // a static body to draw, with Gymnasium's color1/color2
    b2Body* body;
    std::array<uint8_t, 3> color1, color2;
  };

  struct TerrainCursor;  // _generate_terrain's loop variables

  // reset's parts, in Gymnasium's order of random draws and Box2D calls.
  void generate_terrain();
  void generate_clouds();
  void create_walker();
  // generate_terrain's parts: one terrain step's height (and obstacle), an obstacle's first
  // step, one static polygon body, the ground's edge bodies; np_random.integers(lo, hi).
  void shape_terrain_step(TerrainCursor& cursor, int i, double x);
  void start_pit(TerrainCursor& cursor, double x);
  void start_stairs(TerrainCursor& cursor, double x);
  void add_terrain_polygon(const std::array<std::array<double, 2>, 4>& poly);
  void create_ground_edges();
  int64_t integers(int64_t lo, int64_t hi);
  // create_walker's parts: the hull with its push; leg part k (upper on a hip joint to the
  // hull, lower on a knee joint to part k - 1) on side i = -1 or +1.
  void create_hull();
  void create_upper_leg(int i, int k);
  void create_lower_leg(int i, int k);
  // render's parts: sky, clouds and ground fill; the drawlist's bodies; the start flag.
  void draw_scenery(Canvas& canvas, double view_x0) const;
  void draw_bodies(Canvas& canvas, double px) const;
  void draw_flag(Canvas& canvas, double px) const;
  // BipedalWalker.step without the TimeLimit wrapper.
  StepResult advance(std::span<const float> action, std::span<float> obs);

  bool hardcore_;
  const EnvSpec& spec_;
  np::Generator rng_{0};  // Gymnasium's np_random; until reset(seed) the stream of seed 0

  std::unique_ptr<Physics> physics_;
  b2Body* hull_ = nullptr;
  std::array<b2Body*, 4> legs_{};            // upper 0, lower 0, upper 1, lower 1
  std::array<b2RevoluteJoint*, 4> joints_{};  // hip 0, knee 0, hip 1, knee 1
  std::array<bool, 4> ground_contact_{};      // per leg part; only the lower parts are set

  std::array<double, kTerrainLength> terrain_x_{};
  std::array<double, kTerrainLength> terrain_y_{};
  std::array<TerrainKind, kTerrainLength> terrain_kinds_{};
  std::vector<TerrainBody> terrain_bodies_;  // Gymnasium's self.terrain, drawing order
  std::array<Cloud, kTerrainLength / 20> clouds_{};

  bool game_over_ = false;
  bool has_prev_shaping_ = false;
  double prev_shaping_ = 0.0;
  double torque_cost_ = 0.0;
  double scroll_ = 0.0;
  int elapsed_steps_ = 0;  // Gymnasium's TimeLimit wrapper, counted since the last reset
  bool started_ = false;
};

}  // namespace polyak
