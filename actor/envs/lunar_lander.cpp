#include "actor/envs/lunar_lander.h"

#include <box2d/box2d.h>
#include <spdlog/spdlog.h>

#include <algorithm>
#include <cmath>
#include <numbers>
#include <stdexcept>
#include <string>

#include "actor/render/canvas.h"

// Box2D 2.3 (pybox2d, what Gymnasium runs) vs 2.4.1 (Debian, what this file uses). Where
// 2.4 differs, this port keeps Gymnasium's behaviour wherever the API allows:
// - b2EdgeShape::Set(v1, v2) is SetTwoSided(v1, v2) in 2.4 (2.4 adds one-sided edges with
//   ghost vertices; pybox2d's edgeShape(vertices=...) is the two-sided kind).
// - b2_maxPolygonVertices is 8 in 2.4.1 and 16 in pybox2d's b2Settings.h: LANDER_POLY has
//   6 vertices, so both fit.
// - b2_velocityThreshold (1.0) became the per-fixture b2FixtureDef::restitutionThreshold,
//   default 1.0: the same value (and every restitution here is 0 anyway).
// - b2_aabbMultiplier is 4 in 2.4.1, 2 in 2.3: only the broad-phase's fat AABBs (when
//   contacts are created, not when they touch), not the physics.
// - Solvers changed in 2.4 and no setting restores 2.3's: the revolute joint solves its
//   limit as two one-sided speculative constraints after the motor and then the point
//   constraint (2.3: a 3x3 block solve of point and limit), and the edge-polygon manifold
//   (b2CollideEdgeAndPolygon) was rewritten. Trajectories therefore differ from pybox2d's
//   after contacts and in the legs' spring transients, not only by the random streams.
// - b2PolygonShape::Set computes the centroid and mass about the first vertex in 2.4 (about
//   the origin in 2.3): the same mass properties up to float rounding.
// - float32 is float, user data is b2BodyUserData (not used: bodies are compared by pointer).
// Everything else used here (b2World(gravity), bodies, fixtures and filters, revolute joint
// limits and motor, ApplyForceToCenter/ApplyLinearImpulse/ApplyTorque, Step, sleep
// tolerances b2_timeToSleep 0.5 s, b2_linearSleepTolerance 0.01, b2_angularSleepTolerance
// 2 degrees, b2_linearSlop 0.005, b2_polygonRadius) is the same in both.

namespace polyak {
namespace {

// Module constants of gymnasium/envs/box2d/lunar_lander.py (Gymnasium 1.x).
constexpr double kFps = 50;                 // FPS
constexpr double kScale = 30.0;             // SCALE
constexpr double kMainEnginePower = 13.0;   // MAIN_ENGINE_POWER
constexpr double kSideEnginePower = 0.6;    // SIDE_ENGINE_POWER
constexpr double kInitialRandom = 1000.0;   // INITIAL_RANDOM
// LANDER_POLY, in pixels.
constexpr std::array<std::array<double, 2>, 6> kLanderPoly = {
    {{-14, +17}, {-17, 0}, {-17, -10}, {+17, -10}, {+17, 0}, {+14, +17}}};
constexpr double kLegAway = 20;             // LEG_AWAY
constexpr double kLegDown = 18;             // LEG_DOWN
constexpr double kLegW = 2, kLegH = 8;      // LEG_W, LEG_H
constexpr double kLegSpringTorque = 40;     // LEG_SPRING_TORQUE
constexpr double kSideEngineHeight = 14;    // SIDE_ENGINE_HEIGHT
constexpr double kSideEngineAway = 12;      // SIDE_ENGINE_AWAY
constexpr double kMainEngineYLocation = 4;  // MAIN_ENGINE_Y_LOCATION
constexpr double kViewportW = 600;          // VIEWPORT_W
constexpr double kViewportH = 400;          // VIEWPORT_H
// step: the side impulse point uses 17 where SIDE_ENGINE_HEIGHT (14) was presumably meant
// (Gymnasium's own comment: an orientation-dependent torque, kept as is).
constexpr double kSideEngineTipOffset = 17;

// reset: W = VIEWPORT_W / SCALE, H = VIEWPORT_H / SCALE.
constexpr double kW = kViewportW / kScale;
constexpr double kH = kViewportH / kScale;
// reset: initial_y = VIEWPORT_H / SCALE, initial_x = VIEWPORT_W / SCALE / 2 (the lander's
// start, the legs' too).
constexpr double kInitialY = kViewportH / kScale;
constexpr double kInitialX = kViewportW / kScale / 2;

// Collision filters of reset's fixtureDefs: lander 0x0010, legs 0x0020, both with
// maskBits 0x001 (collide only with the ground, whose fixtures keep the default category 1).
constexpr uint16_t kLanderCategory = 0x0010;
constexpr uint16_t kLegCategory = 0x0020;
constexpr uint16_t kGroundMask = 0x001;

// Wind (step): tanh(sin(2 k t) + sin(pi k t)) with k = 0.01, the offsets C drawn in reset by
// np_random.integers(-9999, 9999), i.e. in [-9999, 9998].
constexpr int64_t kWindIndexLow = -9999;
constexpr int64_t kWindIndexHigh = 9999;  // exclusive

// render: flag pole 50 pixels tall, flag a triangle 25 x 10 pixels; colours.
constexpr double kFlagPole = 50, kFlagLength = 25, kFlagHeight = 10;
constexpr Rgb kWhite{255, 255, 255};
constexpr Rgb kBlack{0, 0, 0};
constexpr Rgb kFlag{204, 204, 0};
constexpr Rgb kBodyColor1{128, 102, 230};  // lander.color1, leg.color1
constexpr Rgb kBodyColor2{77, 77, 128};    // lander.color2, leg.color2

b2Vec2 vec(double x, double y) { return b2Vec2(static_cast<float>(x), static_cast<float>(y)); }

// The wind and turbulence profile of step: tanh(sin(0.02 i) + sin(pi * 0.01 i)).
double wind_profile(int64_t index) {
  const double i = static_cast<double>(index);
  return std::tanh(std::sin(0.02 * i) + std::sin(std::numbers::pi * 0.01 * i));
}

// np.sign for a value already known to be non-zero.
double sign(double x) { return x > 0 ? 1.0 : -1.0; }

}  // namespace

// ContactDetector of lunar_lander.py: the lander touching anything (only the ground can be
// touched) ends the game; a leg's ground_contact follows its latest begin/end event (a
// plain flag, as in Gymnasium, not a count of touching edges).
class LunarLanderContinuous::ContactDetector final : public b2ContactListener {
 public:
  explicit ContactDetector(LunarLanderContinuous& env) : env_(env) {}

  void BeginContact(b2Contact* contact) override {
    const b2Body* a = contact->GetFixtureA()->GetBody();
    const b2Body* b = contact->GetFixtureB()->GetBody();
    if (env_.lander_ == a || env_.lander_ == b) env_.game_over_ = true;
    for (int i = 0; i < 2; ++i) {
      if (env_.legs_[i] == a || env_.legs_[i] == b) env_.leg_contact_[i] = true;
    }
  }

  void EndContact(b2Contact* contact) override {
    const b2Body* a = contact->GetFixtureA()->GetBody();
    const b2Body* b = contact->GetFixtureB()->GetBody();
    for (int i = 0; i < 2; ++i) {
      if (env_.legs_[i] == a || env_.legs_[i] == b) env_.leg_contact_[i] = false;
    }
  }

 private:
  LunarLanderContinuous& env_;
};

LunarLanderContinuous::LunarLanderContinuous(LunarLanderOptions options)
    : options_(options),
      contact_detector_(std::make_unique<ContactDetector>(*this)) {
  // LunarLander.__init__: assert -12.0 < gravity and gravity < 0.0 (false for NaN too).
  if (!(-12.0 < options_.gravity && options_.gravity < 0.0)) {
    throw std::invalid_argument("LunarLanderContinuous-v3: gravity is " +
                                std::to_string(options_.gravity) +
                                ", must be between -12 and 0 (exclusive)");
  }
  if (!std::isfinite(options_.wind_power) || !std::isfinite(options_.turbulence_power)) {
    throw std::invalid_argument(
        "LunarLanderContinuous-v3: wind_power and turbulence_power must be finite "
        "(recommended ranges [0, 20] and [0, 2])");
  }
  // LunarLander.__init__ only warns outside the recommended ranges.
  if (options_.wind_power < 0.0 || options_.wind_power > 20.0) {
    spdlog::warn("LunarLanderContinuous-v3: wind_power value is recommended to be between 0.0 "
                 "and 20.0 (current value: {})",
                 options_.wind_power);
  }
  if (options_.turbulence_power < 0.0 || options_.turbulence_power > 2.0) {
    spdlog::warn("LunarLanderContinuous-v3: turbulence_power value is recommended to be "
                 "between 0.0 and 2.0 (current value: {})",
                 options_.turbulence_power);
  }
}

LunarLanderContinuous::~LunarLanderContinuous() = default;

bool LunarLanderContinuous::lander_awake() const {
  return lander_ != nullptr && lander_->IsAwake();
}

void LunarLanderContinuous::reset(std::optional<uint64_t> seed, std::span<float> obs) {
  check_span_size(id(), "observation", obs.size(), 8);
  if (seed) rng_ = np::Generator(*seed);

  // A new world each episode (Gymnasium v3, the workaround for issue #728); destroying the
  // old one destroys its bodies and joints.
  world_.reset();
  world_ = std::make_unique<b2World>(vec(0, options_.gravity));
  world_->SetContactListener(contact_detector_.get());
  game_over_ = false;
  has_prev_shaping_ = false;
  prev_shaping_ = 0.0;
  leg_contact_ = {false, false};

  // Gymnasium's order of random draws and of Box2D calls: terrain heights, the moon, the
  // lander, its initial push (and wind offsets), the legs.
  generate_terrain();
  create_moon();
  create_lander();
  push_lander();
  create_legs();

  // return self.step(np.array([0, 0]))[0]: one uncounted step.
  advance(0.0, 0.0, obs);
  elapsed_steps_ = 0;
}

void LunarLanderContinuous::generate_terrain() {
  // Terrain: CHUNKS + 1 heights ~ U(0, H/2); the five around the middle flattened to the
  // helipad height H/4; smoothed over neighbours with 0.33 (not 1/3) as Gymnasium does,
  // where height[i - 1] at i = 0 is Python's height[-1], the last (12th) height.
  std::array<double, kChunks + 1> height;
  for (double& h : height) h = rng_.uniform(0.0, kH / 2);
  for (int i = 0; i < kChunks; ++i) chunk_x_[i] = kW / (kChunks - 1) * i;
  helipad_x1_ = chunk_x_[kChunks / 2 - 1];
  helipad_x2_ = chunk_x_[kChunks / 2 + 1];
  helipad_y_ = kH / 4;
  for (int i = kChunks / 2 - 2; i <= kChunks / 2 + 2; ++i) height[i] = helipad_y_;
  for (int i = 0; i < kChunks; ++i) {
    const double before = height[i == 0 ? kChunks : i - 1];
    smooth_y_[i] = 0.33 * (before + height[i] + height[i + 1]);
  }
}

void LunarLanderContinuous::create_moon() {
  // The moon: a static body with a bottom edge (default fixture: friction 0.2) and one
  // edge per chunk (density 0, friction 0.1).
  b2BodyDef moon_def;  // b2_staticBody
  moon_ = world_->CreateBody(&moon_def);
  {
    b2EdgeShape bottom;
    bottom.SetTwoSided(vec(0, 0), vec(kW, 0));
    b2FixtureDef fixture;
    fixture.shape = &bottom;
    moon_->CreateFixture(&fixture);
  }
  for (int i = 0; i < kChunks - 1; ++i) {
    b2EdgeShape edge;
    edge.SetTwoSided(vec(chunk_x_[i], smooth_y_[i]), vec(chunk_x_[i + 1], smooth_y_[i + 1]));
    b2FixtureDef fixture;
    fixture.shape = &edge;
    fixture.density = 0;
    fixture.friction = 0.1f;
    moon_->CreateFixture(&fixture);
  }
}

void LunarLanderContinuous::create_lander() {
  // The lander body.
  b2BodyDef def;
  def.type = b2_dynamicBody;
  def.position = vec(kInitialX, kInitialY);
  def.angle = 0.0f;
  lander_ = world_->CreateBody(&def);
  std::array<b2Vec2, kLanderPoly.size()> vertices;
  for (std::size_t i = 0; i < kLanderPoly.size(); ++i) {
    vertices[i] = vec(kLanderPoly[i][0] / kScale, kLanderPoly[i][1] / kScale);
  }
  b2PolygonShape shape;
  shape.Set(vertices.data(), static_cast<int32>(vertices.size()));
  b2FixtureDef fixture;
  fixture.shape = &shape;
  fixture.density = 5.0f;
  fixture.friction = 0.1f;
  fixture.filter.categoryBits = kLanderCategory;
  fixture.filter.maskBits = kGroundMask;
  fixture.restitution = 0.0f;
  lander_->CreateFixture(&fixture);
}

void LunarLanderContinuous::push_lander() {
  // The initial random push, applied by the first world step.
  const double force_x = rng_.uniform(-kInitialRandom, kInitialRandom);
  const double force_y = rng_.uniform(-kInitialRandom, kInitialRandom);
  lander_->ApplyForceToCenter(vec(force_x, force_y), true);

  if (options_.enable_wind) {
    wind_idx_ = rng_.integers(kWindIndexLow, kWindIndexHigh);  // np_random.integers(-9999, 9999)
    torque_idx_ = rng_.integers(kWindIndexLow, kWindIndexHigh);
  }
}

void LunarLanderContinuous::create_legs() {
  // The legs, i = -1 then +1: legs_[0] hangs on the +x side.
  for (int k = 0; k < 2; ++k) {
    const double i = k == 0 ? -1.0 : 1.0;
    b2BodyDef def;
    def.type = b2_dynamicBody;
    def.position = vec(kInitialX - i * kLegAway / kScale, kInitialY);
    def.angle = static_cast<float>(i * 0.05);
    b2Body* leg = world_->CreateBody(&def);
    b2PolygonShape shape;
    shape.SetAsBox(static_cast<float>(kLegW / kScale), static_cast<float>(kLegH / kScale));
    b2FixtureDef fixture;
    fixture.shape = &shape;
    fixture.density = 1.0f;
    fixture.restitution = 0.0f;
    fixture.filter.categoryBits = kLegCategory;
    fixture.filter.maskBits = kGroundMask;
    leg->CreateFixture(&fixture);
    legs_[k] = leg;

    b2RevoluteJointDef joint;
    joint.bodyA = lander_;
    joint.bodyB = leg;
    joint.localAnchorA = vec(0, 0);
    joint.localAnchorB = vec(i * kLegAway / kScale, kLegDown / kScale);
    // pybox2d's revoluteJointDef(bodyA=..., bodyB=...) sets referenceAngle to
    // bodyB.angle - bodyA.angle when not given (Box2D's own default is 0).
    joint.referenceAngle = leg->GetAngle() - lander_->GetAngle();
    joint.enableMotor = true;
    joint.enableLimit = true;
    joint.maxMotorTorque = static_cast<float>(kLegSpringTorque);
    joint.motorSpeed = static_cast<float>(+0.3 * i);  // "low enough not to jump back"
    if (k == 0) {
      joint.lowerAngle = static_cast<float>(+0.9 - 0.5);
      joint.upperAngle = static_cast<float>(+0.9);
    } else {
      joint.lowerAngle = static_cast<float>(-0.9);
      joint.upperAngle = static_cast<float>(-0.9 + 0.5);
    }
    world_->CreateJoint(&joint);
  }
}

void LunarLanderContinuous::set_state(std::span<const double>, std::span<float>) {
  throw std::invalid_argument(
      "LunarLanderContinuous-v3: the physical state cannot be set: it is the whole Box2D "
      "world (terrain, lander and leg bodies, joints, contacts, sleep timers), not a vector; "
      "start episodes with reset(seed) instead");
}

StepResult LunarLanderContinuous::step(std::span<const float> action, std::span<float> obs) {
  if (!world_) throw std::logic_error("LunarLanderContinuous-v3: step() before reset()");
  check_span_size(id(), "action", action.size(), 2);
  check_span_size(id(), "observation", obs.size(), 8);
  // np.clip(action, -1, +1).astype(np.float64).
  const double main = std::clamp(static_cast<double>(action[0]), -1.0, 1.0);
  const double lateral = std::clamp(static_cast<double>(action[1]), -1.0, 1.0);
  StepResult result = advance(main, lateral, obs);
  // TimeLimit wrapper: truncated = elapsed_steps >= max_episode_steps.
  ++elapsed_steps_;
  result.truncated = elapsed_steps_ >= max_episode_steps();
  return result;
}

void LunarLanderContinuous::apply_wind() {
  // Only while no leg touches the ground; the indices advance only then.
  if (!options_.enable_wind || leg_contact_[0] || leg_contact_[1]) return;
  const double wind_mag = wind_profile(wind_idx_) * options_.wind_power;
  ++wind_idx_;
  lander_->ApplyForceToCenter(vec(wind_mag, 0.0), true);
  const double torque_mag = wind_profile(torque_idx_) * options_.turbulence_power;
  ++torque_idx_;
  lander_->ApplyTorque(static_cast<float>(torque_mag), true);
}

LunarLanderContinuous::Engines LunarLanderContinuous::fire_engines(double main, double lateral) {
  // tip: (sin, cos) of the lander's angle; side: (-tip.y, tip.x).
  const double angle = lander_->GetAngle();
  const double tip0 = std::sin(angle), tip1 = std::cos(angle);
  const double side0 = -tip1, side1 = tip0;
  // Two draws every step, used or not, each U(-1, 1) / SCALE.
  const double dispersion0 = rng_.uniform(-1.0, +1.0) / kScale;
  const double dispersion1 = rng_.uniform(-1.0, +1.0) / kScale;

  Engines engines;
  if (main > 0.0) {
    const double m_power = (std::clamp(main, 0.0, 1.0) + 1.0) * 0.5;  // 0.5..1.0
    // "4 is move a bit downwards, +-2 for randomness".
    const double ox =
        tip0 * (kMainEngineYLocation / kScale + 2 * dispersion0) + side0 * dispersion1;
    const double oy =
        -tip1 * (kMainEngineYLocation / kScale + 2 * dispersion0) - side1 * dispersion1;
    const b2Vec2 position = lander_->GetPosition();
    const double impulse_x = position.x + ox;
    const double impulse_y = position.y + oy;
    lander_->ApplyLinearImpulse(
        vec(-ox * kMainEnginePower * m_power, -oy * kMainEnginePower * m_power),
        vec(impulse_x, impulse_y), true);
    engines.main_power = m_power;
  }

  if (std::abs(lateral) > 0.5) {
    const double direction = sign(lateral);
    const double s_power = std::clamp(std::abs(lateral), 0.5, 1.0);
    const double ox =
        tip0 * dispersion0 + side0 * (3 * dispersion1 + direction * kSideEngineAway / kScale);
    const double oy =
        -tip1 * dispersion0 - side1 * (3 * dispersion1 + direction * kSideEngineAway / kScale);
    const b2Vec2 position = lander_->GetPosition();
    const double impulse_x = position.x + ox - tip0 * kSideEngineTipOffset / kScale;
    const double impulse_y = position.y + oy + tip1 * kSideEngineHeight / kScale;
    lander_->ApplyLinearImpulse(
        vec(-ox * kSideEnginePower * s_power, -oy * kSideEnginePower * s_power),
        vec(impulse_x, impulse_y), true);
    engines.side_power = s_power;
  }
  return engines;
}

StepResult LunarLanderContinuous::advance(double main, double lateral, std::span<float> obs) {
  apply_wind();
  const Engines engines = fire_engines(main, lateral);
  main_power_ = engines.main_power;
  side_power_ = engines.side_power;

  // self.world.Step(1.0 / FPS, 6 * 30, 2 * 30): velocity and position iterations.
  world_->Step(static_cast<float>(1.0 / kFps), 6 * 30, 2 * 30);

  const b2Vec2 pos = lander_->GetPosition();
  const b2Vec2 vel = lander_->GetLinearVelocity();
  const double px = pos.x, py = pos.y, vx = vel.x, vy = vel.y;
  const std::array<double, 8> state = {
      (px - kViewportW / kScale / 2) / (kViewportW / kScale / 2),
      (py - (helipad_y_ + kLegDown / kScale)) / (kViewportH / kScale / 2),
      vx * (kViewportW / kScale / 2) / kFps,
      vy * (kViewportH / kScale / 2) / kFps,
      static_cast<double>(lander_->GetAngle()),
      20.0 * static_cast<double>(lander_->GetAngularVelocity()) / kFps,
      leg_contact_[0] ? 1.0 : 0.0,
      leg_contact_[1] ? 1.0 : 0.0,
  };
  for (std::size_t i = 0; i < state.size(); ++i) obs[i] = static_cast<float>(state[i]);

  // "And ten points for legs contact, the idea is if you lose contact again after landing,
  // you get negative reward."
  const double shaping = -100 * std::sqrt(state[0] * state[0] + state[1] * state[1]) -
                         100 * std::sqrt(state[2] * state[2] + state[3] * state[3]) -
                         100 * std::abs(state[4]) + 10 * state[6] + 10 * state[7];
  StepResult result;
  if (has_prev_shaping_) result.reward = shaping - prev_shaping_;
  prev_shaping_ = shaping;
  has_prev_shaping_ = true;
  result.reward -= engines.main_power * 0.30;  // "less fuel spent is better"
  result.reward -= engines.side_power * 0.03;

  if (game_over_ || std::abs(state[0]) >= 1.0) {
    result.terminated = true;
    result.reward = -100;
  }
  if (!lander_->IsAwake()) {
    result.terminated = true;
    result.reward = +100;
  }
  return result;
}

void LunarLanderContinuous::render(Canvas& canvas) const {
  if (!world_) throw std::logic_error("LunarLanderContinuous-v3: render() before reset()");
  // Gymnasium draws world * SCALE pixels on a 600 x 400 surface and flips it vertically:
  // the world with y up, 30 pixels per unit. Lengths given in pixels are converted to
  // world units so that any canvas width fits.
  const double scale = canvas.width() / kW;
  canvas.set_view(0, 0, scale);
  const double line_px = std::max(1.0, canvas.width() / kViewportW);
  canvas.clear(kWhite);

  // sky_polys: above each terrain chunk up to H, black.
  for (int i = 0; i < kChunks - 1; ++i) {
    const std::array<Point, 4> sky = {Point{chunk_x_[i], smooth_y_[i]},
                                      Point{chunk_x_[i + 1], smooth_y_[i + 1]},
                                      Point{chunk_x_[i + 1], kH}, Point{chunk_x_[i], kH}};
    canvas.fill_polygon(sky, kBlack);
  }

  // drawlist = [lander] + legs: each polygon fixture filled with color1, outlined with
  // color2 (aalines, closed).
  for (const b2Body* body : {lander_, legs_[0], legs_[1]}) {
    const b2Transform& transform = body->GetTransform();
    for (const b2Fixture* f = body->GetFixtureList(); f != nullptr; f = f->GetNext()) {
      if (f->GetType() != b2Shape::e_polygon) continue;
      const auto* polygon = static_cast<const b2PolygonShape*>(f->GetShape());
      std::array<Point, b2_maxPolygonVertices + 1> path;
      const int n = polygon->m_count;
      for (int v = 0; v < n; ++v) {
        const b2Vec2 p = b2Mul(transform, polygon->m_vertices[v]);
        path[v] = {p.x, p.y};
      }
      path[n] = path[0];
      canvas.fill_polygon(std::span<const Point>(path.data(), n), kBodyColor1);
      canvas.draw_polyline(std::span<const Point>(path.data(), n + 1), kBodyColor2, line_px);
    }
  }

  // Helipad flags: a white pole 50 pixels up from helipad_y, a yellow triangle at its top.
  // (Gymnasium draws them after every fixture; drawing them once, last, gives the same frame.)
  for (const double x : {helipad_x1_, helipad_x2_}) {
    const double flag_y1 = helipad_y_;
    const double flag_y2 = flag_y1 + kFlagPole / kScale;
    canvas.draw_line({x, flag_y1}, {x, flag_y2}, kWhite, line_px);
    const std::array<Point, 3> flag = {
        Point{x, flag_y2}, Point{x, flag_y2 - kFlagHeight / kScale},
        Point{x + kFlagLength / kScale, flag_y2 - kFlagHeight / 2 / kScale}};
    canvas.fill_polygon(flag, kFlag);
  }
}

}  // namespace polyak
