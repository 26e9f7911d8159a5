#include "actor/envs/bipedal_walker.h"

#include <box2d/box2d.h>

#include <algorithm>
#include <cmath>
#include <numbers>
#include <stdexcept>
#include <string>

#include "actor/render/canvas.h"

// Every constant below is Gymnasium 1.x's, from gymnasium/envs/box2d/bipedal_walker.py unless
// said otherwise; expressions keep Python's evaluation order so values round the same way.
// Gymnasium runs Box2D 2.3 (pybox2d 2.3.10); this port runs Box2D 2.4.1. Comments marked
// "Box2D 2.4:" name each place where 2.4 forces different code or behaves differently.
// Settings that changed without touching this code: b2_aabbMultiplier 2 -> 4 (how far fat
// AABBs are stretched along the motion: when contacts are created, not how they act);
// b2_maxPolygonVertices 16 -> 8 (our polygons have at most 5); b2_velocityThreshold became
// the per-fixture restitutionThreshold, same default 1 m/s (every restitution here is 0).

namespace polyak {
namespace {

constexpr int kFps = 50;                   // FPS
constexpr double kScale = 30.0;            // SCALE
constexpr double kMotorsTorque = 80;       // MOTORS_TORQUE
constexpr double kSpeedHip = 4;            // SPEED_HIP
constexpr double kSpeedKnee = 6;           // SPEED_KNEE
constexpr double kLidarRange = 160 / kScale;  // LIDAR_RANGE
constexpr double kInitialRandom = 5;       // INITIAL_RANDOM
// HULL_POLY, in pixels (divided by SCALE for the fixture).
constexpr std::array<std::array<double, 2>, 5> kHullPoly{
    {{-30, +9}, {+6, +9}, {+34, +1}, {+34, -8}, {-30, -8}}};
constexpr double kLegDown = -8 / kScale;   // LEG_DOWN
constexpr double kLegW = 8 / kScale;       // LEG_W
constexpr double kLegH = 34 / kScale;      // LEG_H
constexpr double kViewportW = 600;         // VIEWPORT_W
constexpr double kViewportH = 400;         // VIEWPORT_H
constexpr double kTerrainStep = 14 / kScale;  // TERRAIN_STEP
constexpr double kTerrainHeight = kViewportH / kScale / 4;     // TERRAIN_HEIGHT
constexpr int kTerrainGrass = 10;          // TERRAIN_GRASS
constexpr int kTerrainStartpad = 20;       // TERRAIN_STARTPAD
constexpr double kFriction = 2.5;          // FRICTION

// Collision filtering: HULL_FD, LEG_FD and LOWER_FD are category 0x0020 with mask 0x001
// (they collide with the ground only); fd_edge is category 0x0001; fd_polygon keeps Box2D's
// defaults (category 0x0001, mask 0xFFFF).
constexpr uint16 kGroundCategory = 0x0001;
constexpr uint16 kWalkerCategory = 0x0020;
constexpr uint16 kWalkerMask = 0x001;

// BipedalWalker.render colours (color1 fill, color2 outline).
constexpr Rgb kSky{215, 215, 255};
constexpr Rgb kCloud{255, 255, 255};
constexpr Rgb kTerrainFill{102, 153, 76};
constexpr Rgb kLidar{255, 0, 0};
constexpr Rgb kHull1{127, 51, 229}, kHull2{76, 76, 127};
constexpr Rgb kFlag{230, 51, 0};
constexpr Rgb kBlack{0, 0, 0};

double sign(double v) { return v > 0 ? 1.0 : v < 0 ? -1.0 : v; }  // np.sign (NaN stays NaN)
double clip01(double v) { return std::clamp(v, 0.0, 1.0); }

b2Vec2 vec(double x, double y) { return {static_cast<float>(x), static_cast<float>(y)}; }
Rgb rgb(const std::array<uint8_t, 3>& c) { return {c[0], c[1], c[2]}; }

// Box2D 2.3 (pybox2d) vs 2.4 when a motor is set. 2.3's b2RevoluteJoint::SetMotorSpeed and
// SetMaxMotorTorque always call SetAwake(true) on both bodies, and 2.3's SetAwake(true) only
// wakes a sleeping body (an awake body keeps its sleep timer). Box2D 2.4: the setters wake
// only when the value changes, and SetAwake(true) also restarts the sleep timer of an awake
// body. Through the public API a walker at rest would then never wake under a constant
// action, and a changing action would keep it from ever falling asleep. To keep 2.3's
// behaviour the motor fields are written directly (the standard explicit-instantiation
// access idiom: access checks do not apply to names in explicit instantiations,
// [temp.spec.general]/6) and sleeping bodies are woken as 2.3 would.
template <typename Tag, typename Tag::type kMember>
struct MemberAccess {
  friend typename Tag::type member(Tag) { return kMember; }
};
struct MotorSpeedTag {
  using type = float b2RevoluteJoint::*;
  friend type member(MotorSpeedTag);
};
struct MaxMotorTorqueTag {
  using type = float b2RevoluteJoint::*;
  friend type member(MaxMotorTorqueTag);
};
template struct MemberAccess<MotorSpeedTag, &b2RevoluteJoint::m_motorSpeed>;
template struct MemberAccess<MaxMotorTorqueTag, &b2RevoluteJoint::m_maxMotorTorque>;

// Box2D 2.3's joint.motorSpeed = speed; joint.maxMotorTorque = torque.
void set_motor(b2RevoluteJoint* joint, float speed, float torque) {
  joint->*member(MotorSpeedTag{}) = speed;
  joint->*member(MaxMotorTorqueTag{}) = torque;
  for (b2Body* body : {joint->GetBodyA(), joint->GetBodyB()}) {
    if (!body->IsAwake()) body->SetAwake(true);
  }
}

// reset: init_x = TERRAIN_STEP * TERRAIN_STARTPAD / 2, init_y = TERRAIN_HEIGHT + 2 * LEG_H
// (the hull's start; the legs hang below it).
constexpr double kInitX = kTerrainStep * kTerrainStartpad / 2;
constexpr double kInitY = kTerrainHeight + 2 * kLegH;

// LEG_FD and LOWER_FD without their shapes: boxes, density 1.0, restitution 0.0, Box2D's
// default friction 0.2.
b2FixtureDef leg_fixture() {
  b2FixtureDef leg_fd;
  leg_fd.density = 1.0f;
  leg_fd.restitution = 0.0f;
  leg_fd.filter.categoryBits = kWalkerCategory;
  leg_fd.filter.maskBits = kWalkerMask;
  return leg_fd;
}

// pybox2d's revoluteJointDef(bodyA=..., bodyB=...) sets referenceAngle = bodyB.angle -
// bodyA.angle (Box2D's own default is 0), so every joint angle starts at 0.
float reference_angle(const b2Body* a, const b2Body* b) {
  return static_cast<float>(static_cast<double>(b->GetAngle()) - static_cast<double>(a->GetAngle()));
}

// One body of self.drawlist: polygons filled with color1 and outlined with color2, edges as
// color1 lines.
void draw_body(Canvas& canvas, const b2Body* body, Rgb color1, Rgb color2, double px) {
  const b2Transform& xf = body->GetTransform();
  for (const b2Fixture* f = body->GetFixtureList(); f != nullptr; f = f->GetNext()) {
    const b2Shape* shape = f->GetShape();
    if (shape->GetType() == b2Shape::e_polygon) {
      const auto* polygon = static_cast<const b2PolygonShape*>(shape);
      std::array<Point, b2_maxPolygonVertices + 1> path;
      const int n = polygon->m_count;
      for (int k = 0; k < n; ++k) {
        const b2Vec2 v = b2Mul(xf, polygon->m_vertices[k]);
        path[k] = {v.x, v.y};
      }
      canvas.fill_polygon(std::span<const Point>(path.data(), n), color1);
      path[n] = path[0];
      canvas.draw_polyline(std::span<const Point>(path.data(), n + 1), color2, px);
    } else if (shape->GetType() == b2Shape::e_edge) {
      const auto* edge = static_cast<const b2EdgeShape*>(shape);
      const b2Vec2 a = b2Mul(xf, edge->m_vertex1), b = b2Mul(xf, edge->m_vertex2);
      canvas.draw_line({a.x, a.y}, {b.x, b.y}, color1, px);
    }
  }
}

}  // namespace

struct BipedalWalker::Physics {
  // ContactDetector: BeginContact sets game_over when the hull touches anything (it collides
  // with the ground only) and ground_contact of a lower leg; EndContact clears the latter.
  class ContactDetector final : public b2ContactListener {
   public:
    explicit ContactDetector(BipedalWalker& env) : env_(env) {}
    void BeginContact(b2Contact* contact) override {
      const b2Body* a = contact->GetFixtureA()->GetBody();
      const b2Body* b = contact->GetFixtureB()->GetBody();
      if (env_.hull_ == a || env_.hull_ == b) env_.game_over_ = true;
      for (int leg : {1, 3}) {
        if (env_.legs_[leg] == a || env_.legs_[leg] == b) env_.ground_contact_[leg] = true;
      }
    }
    void EndContact(b2Contact* contact) override {
      const b2Body* a = contact->GetFixtureA()->GetBody();
      const b2Body* b = contact->GetFixtureB()->GetBody();
      for (int leg : {1, 3}) {
        if (env_.legs_[leg] == a || env_.legs_[leg] == b) env_.ground_contact_[leg] = false;
      }
    }

   private:
    BipedalWalker& env_;
  };

  // LidarCallback: keeps the closest fixture of category bit 1 (the ground) along the ray
  // by clipping the ray to each hit; other fixtures are ignored (return -1).
  struct LidarRay final : public b2RayCastCallback {
    b2Vec2 p1{0, 0}, p2{0, 0};
    float fraction = 1.0f;
    float ReportFixture(b2Fixture* fixture, const b2Vec2& point, const b2Vec2&,
                        float hit_fraction) override {
      if ((fixture->GetFilterData().categoryBits & 1) == 0) return -1;
      p2 = point;
      fraction = hit_fraction;
      return hit_fraction;
    }
  };

  // b2World() in pybox2d: gravity (0, -10), doSleep = True (Box2D's default allowSleep).
  explicit Physics(BipedalWalker& env) : detector(env), world(b2Vec2(0.0f, -10.0f)) {
    world.SetContactListener(&detector);
  }
  ~Physics() { world.SetContactListener(nullptr); }  // _destroy: no callbacks on teardown

  ContactDetector detector;
  std::array<LidarRay, 10> lidar;
  b2World world;  // last: destroyed first
};

BipedalWalker::BipedalWalker(bool hardcore)
    : hardcore_(hardcore), spec_(env_spec(hardcore ? "BipedalWalkerHardcore-v3" : "BipedalWalker-v3")) {}

BipedalWalker::~BipedalWalker() = default;

std::array<double, 2> BipedalWalker::hull_position() const {
  if (hull_ == nullptr) throw std::logic_error(id() + ": hull_position() before reset()");
  const b2Vec2& p = hull_->GetPosition();
  return {p.x, p.y};
}

double BipedalWalker::hull_angle() const {
  if (hull_ == nullptr) throw std::logic_error(id() + ": hull_angle() before reset()");
  return hull_->GetAngle();
}

// _generate_terrain's loop variables, kept from one terrain step to the next.
struct BipedalWalker::TerrainCursor {
  TerrainKind state = TerrainKind::kGrass;
  double velocity = 0.0;
  double y = kTerrainHeight;
  int64_t counter = kTerrainStartpad;
  bool oneshot = false;
  int64_t stair_steps = 0, stair_width = 0, stair_height = 0;
  double original_y = 0;
};

void BipedalWalker::generate_terrain() {
  // _generate_terrain, line by line. GRASS, STUMP, STAIRS, PIT = range(4).
  TerrainCursor cursor;
  terrain_bodies_.clear();
  for (int i = 0; i < kTerrainLength; ++i) {
    const double x = i * kTerrainStep;
    terrain_x_[i] = x;
    terrain_kinds_[i] = cursor.state;
    shape_terrain_step(cursor, i, x);
    cursor.oneshot = false;
    terrain_y_[i] = cursor.y;
    cursor.counter -= 1;
    if (cursor.counter == 0) {
      cursor.counter = integers(kTerrainGrass / 2, kTerrainGrass);
      if (cursor.state == TerrainKind::kGrass && hardcore_) {
        cursor.state = static_cast<TerrainKind>(integers(1, 4));  // integers(1, _STATES_)
        cursor.oneshot = true;
      } else {
        cursor.state = TerrainKind::kGrass;
        cursor.oneshot = true;
      }
    }
  }
  create_ground_edges();
  std::reverse(terrain_bodies_.begin(), terrain_bodies_.end());  // self.terrain.reverse()
}

int64_t BipedalWalker::integers(int64_t lo, int64_t hi) {
  // np_random.integers(lo, hi): uniform in [lo, hi).
  return rng_.integers(lo, hi);
}

void BipedalWalker::shape_terrain_step(TerrainCursor& c, int i, double x) {
  // The body of _generate_terrain's loop for terrain step i at x, by state: the height y
  // and, on an obstacle's first step (oneshot), its polygons.
  using K = TerrainKind;
  if (c.state == K::kGrass && !c.oneshot) {
    c.velocity = 0.8 * c.velocity + 0.01 * sign(kTerrainHeight - c.y);
    if (i > kTerrainStartpad) c.velocity += rng_.uniform(-1, 1) / kScale;
    c.y += c.velocity;
  } else if (c.state == K::kPit && c.oneshot) {
    start_pit(c, x);
  } else if (c.state == K::kPit && !c.oneshot) {
    c.y = c.original_y;
    if (c.counter > 1) c.y -= 4 * kTerrainStep;
  } else if (c.state == K::kStump && c.oneshot) {
    c.counter = integers(1, 3);
    const double size = static_cast<double>(c.counter) * kTerrainStep;
    const double y = c.y;
    add_terrain_polygon({{{x, y}, {x + size, y}, {x + size, y + size}, {x, y + size}}});
  } else if (c.state == K::kStairs && c.oneshot) {
    start_stairs(c, x);
  } else if (c.state == K::kStairs && !c.oneshot) {
    const int64_t s = c.stair_steps * c.stair_width - c.counter - c.stair_height;
    const double n = static_cast<double>(s) / static_cast<double>(c.stair_width);
    c.y = c.original_y + (n * static_cast<double>(c.stair_height)) * kTerrainStep;
  }
}

void BipedalWalker::start_pit(TerrainCursor& c, double x) {
  // A pit's two walls, 4 terrain steps deep, counter steps apart.
  const double y = c.y;
  c.counter = integers(3, 5);
  std::array<std::array<double, 2>, 4> poly{{{x, y},
                                             {x + kTerrainStep, y},
                                             {x + kTerrainStep, y - 4 * kTerrainStep},
                                             {x, y - 4 * kTerrainStep}}};
  add_terrain_polygon(poly);
  for (auto& p : poly) p[0] = p[0] + kTerrainStep * static_cast<double>(c.counter);
  add_terrain_polygon(poly);
  c.counter += 2;
  c.original_y = y;
}

void BipedalWalker::start_stairs(TerrainCursor& c, double x) {
  // stair_steps stairs of stair_width terrain steps, each one step up (or down).
  const double y = c.y;
  c.stair_height = rng_.random() > 0.5 ? +1 : -1;  // np_random.random()
  c.stair_width = integers(4, 5);
  c.stair_steps = integers(3, 5);
  c.original_y = y;
  for (int64_t s = 0; s < c.stair_steps; ++s) {
    const double left = x + static_cast<double>(s * c.stair_width) * kTerrainStep;
    const double right = x + static_cast<double>((1 + s) * c.stair_width) * kTerrainStep;
    const double top = y + static_cast<double>(s * c.stair_height) * kTerrainStep;
    const double bottom = y + static_cast<double>(-1 + s * c.stair_height) * kTerrainStep;
    add_terrain_polygon({{{left, top}, {right, top}, {right, bottom}, {left, bottom}}});
  }
  c.counter = c.stair_steps * c.stair_width;
}

void BipedalWalker::add_terrain_polygon(const std::array<std::array<double, 2>, 4>& poly) {
  // self.fd_polygon: friction FRICTION, Box2D's default density 0 and filter.
  b2PolygonShape polygon;
  b2FixtureDef fd_polygon;
  fd_polygon.shape = &polygon;
  fd_polygon.friction = kFriction;
  std::array<b2Vec2, 4> vertices;
  for (int k = 0; k < 4; ++k) vertices[k] = vec(poly[k][0], poly[k][1]);
  // Box2D 2.4's Set also welds vertices closer than 0.0025 m (none are, here).
  polygon.Set(vertices.data(), 4);
  b2BodyDef def;  // CreateStaticBody: a static body at the origin
  b2Body* body = physics_->world.CreateBody(&def);
  body->CreateFixture(&fd_polygon);
  terrain_bodies_.push_back({body, {255, 255, 255}, {153, 153, 153}});
}

void BipedalWalker::create_ground_edges() {
  // The ground: one two-sided edge body per terrain step, category 0x0001, FRICTION.
  // Box2D 2.4: b2EdgeShape::SetTwoSided replaces 2.3's vertex1/vertex2 with no ghost vertices
  // (pybox2d's edgeShape.vertices = [v1, v2]); 2.4's edge-polygon collision is a rewrite of
  // 2.3's b2EPCollider, so contact points can differ in rounding and at edge joints.
  b2World& world = physics_->world;
  b2EdgeShape edge;
  b2FixtureDef fd_edge;
  fd_edge.shape = &edge;
  fd_edge.friction = kFriction;
  fd_edge.filter.categoryBits = kGroundCategory;
  for (int i = 0; i < kTerrainLength - 1; ++i) {
    edge.SetTwoSided(vec(terrain_x_[i], terrain_y_[i]), vec(terrain_x_[i + 1], terrain_y_[i + 1]));
    b2BodyDef def;
    b2Body* body = world.CreateBody(&def);
    body->CreateFixture(&fd_edge);
    const std::array<uint8_t, 3> color{76, static_cast<uint8_t>(i % 2 == 0 ? 255 : 204), 76};
    terrain_bodies_.push_back({body, color, color});
  }
}

void BipedalWalker::generate_clouds() {
  // _generate_clouds: TERRAIN_LENGTH // 20 five-point clouds (drawing only). Python evaluates
  // each vertex's x draw before its y draw.
  for (Cloud& cloud : clouds_) {
    const double x = rng_.uniform(0, kTerrainLength) * kTerrainStep;
    const double y = kViewportH / kScale * 3 / 4;
    for (int a = 0; a < 5; ++a) {
      const double px = x + 15 * kTerrainStep * std::sin(3.14 * 2 * a / 5) +
                        rng_.uniform(0, 5 * kTerrainStep);
      const double py = y + 5 * kTerrainStep * std::cos(3.14 * 2 * a / 5) +
                        rng_.uniform(0, 5 * kTerrainStep);
      cloud.points[a] = {px, py};
    }
    cloud.x1 = cloud.x2 = cloud.points[0][0];
    for (const auto& p : cloud.points) {
      cloud.x1 = std::min(cloud.x1, p[0]);
      cloud.x2 = std::max(cloud.x2, p[0]);
    }
  }
}

void BipedalWalker::create_walker() {
  // The hull first (with its random push), then for i = -1, +1 an upper leg on a hip joint
  // and a lower leg on a knee joint: legs_ and joints_ 0, 1 for i = -1 and 2, 3 for i = +1.
  // Box2D 2.4: the revolute joint solver was rewritten (2.3 solved the point constraint and
  // an active limit together as one 3x3 block; 2.4 solves the point constraint alone and
  // each limit as a separate one-sided, speculative constraint). Same joint definition and
  // model; trajectories differ by solver rounding, most in the violent first steps where
  // the joints pull the legs 2 * |LEG_DOWN| up onto the hull's anchors.
  create_hull();
  for (int i : {-1, +1}) {
    const int upper = i < 0 ? 0 : 2;
    create_upper_leg(i, upper);
    create_lower_leg(i, upper + 1);
  }
}

void BipedalWalker::create_hull() {
  // HULL_FD: the hull polygon, density 5.0, friction 0.1, restitution 0.0.
  std::array<b2Vec2, 5> hull_vertices;
  for (int k = 0; k < 5; ++k) hull_vertices[k] = vec(kHullPoly[k][0] / kScale, kHullPoly[k][1] / kScale);
  b2PolygonShape hull_shape;
  hull_shape.Set(hull_vertices.data(), 5);
  b2FixtureDef hull_fd;
  hull_fd.shape = &hull_shape;
  hull_fd.density = 5.0f;
  hull_fd.friction = 0.1f;
  hull_fd.filter.categoryBits = kWalkerCategory;
  hull_fd.filter.maskBits = kWalkerMask;
  hull_fd.restitution = 0.0f;

  b2BodyDef hull_def;
  hull_def.type = b2_dynamicBody;
  hull_def.position = vec(kInitX, kInitY);
  hull_ = physics_->world.CreateBody(&hull_def);
  hull_->CreateFixture(&hull_fd);
  hull_->ApplyForceToCenter(vec(rng_.uniform(-kInitialRandom, kInitialRandom), 0), true);
}

void BipedalWalker::create_upper_leg(int i, int k) {
  b2World& world = physics_->world;
  b2PolygonShape leg_shape;
  leg_shape.SetAsBox(static_cast<float>(kLegW / 2), static_cast<float>(kLegH / 2));
  b2FixtureDef leg_fd = leg_fixture();
  leg_fd.shape = &leg_shape;

  b2BodyDef leg_def;
  leg_def.type = b2_dynamicBody;
  leg_def.position = vec(kInitX, kInitY - kLegH / 2 - kLegDown);
  leg_def.angle = static_cast<float>(i * 0.05);
  b2Body* leg = world.CreateBody(&leg_def);
  leg->CreateFixture(&leg_fd);

  b2RevoluteJointDef hip;
  hip.bodyA = hull_;
  hip.bodyB = leg;
  hip.localAnchorA = vec(0, kLegDown);
  hip.localAnchorB = vec(0, kLegH / 2);
  hip.referenceAngle = reference_angle(hull_, leg);
  hip.enableMotor = true;
  hip.enableLimit = true;
  hip.maxMotorTorque = static_cast<float>(kMotorsTorque);
  hip.motorSpeed = static_cast<float>(i);
  hip.lowerAngle = -0.8f;
  hip.upperAngle = 1.1f;
  legs_[k] = leg;
  joints_[k] = static_cast<b2RevoluteJoint*>(world.CreateJoint(&hip));
}

void BipedalWalker::create_lower_leg(int i, int k) {
  b2World& world = physics_->world;
  b2Body* upper = legs_[k - 1];
  b2PolygonShape lower_shape;
  lower_shape.SetAsBox(static_cast<float>(0.8 * kLegW / 2), static_cast<float>(kLegH / 2));
  b2FixtureDef leg_fd = leg_fixture();
  leg_fd.shape = &lower_shape;

  b2BodyDef lower_def;
  lower_def.type = b2_dynamicBody;
  lower_def.position = vec(kInitX, kInitY - kLegH * 3 / 2 - kLegDown);
  lower_def.angle = static_cast<float>(i * 0.05);
  b2Body* lower = world.CreateBody(&lower_def);
  lower->CreateFixture(&leg_fd);

  b2RevoluteJointDef knee;
  knee.bodyA = upper;
  knee.bodyB = lower;
  knee.localAnchorA = vec(0, -kLegH / 2);
  knee.localAnchorB = vec(0, kLegH / 2);
  knee.referenceAngle = reference_angle(upper, lower);
  knee.enableMotor = true;
  knee.enableLimit = true;
  knee.maxMotorTorque = static_cast<float>(kMotorsTorque);
  knee.motorSpeed = 1.0f;
  knee.lowerAngle = -1.6f;
  knee.upperAngle = -0.1f;
  legs_[k] = lower;
  joints_[k] = static_cast<b2RevoluteJoint*>(world.CreateJoint(&knee));
}

void BipedalWalker::reset(std::optional<uint64_t> seed, std::span<float> obs) {
  check_span_size(id(), "observation", obs.size(), 24);
  if (seed) rng_ = np::Generator(*seed);
  // A new world instead of _destroy(): see the header. Pointers into the old one go first.
  hull_ = nullptr;
  legs_ = {};
  joints_ = {};
  terrain_bodies_.clear();
  physics_.reset();
  physics_ = std::make_unique<Physics>(*this);

  game_over_ = false;
  has_prev_shaping_ = false;
  prev_shaping_ = 0.0;
  torque_cost_ = 0.0;
  scroll_ = 0.0;
  ground_contact_ = {};
  generate_terrain();
  generate_clouds();
  create_walker();

  elapsed_steps_ = 0;
  started_ = true;
  // reset() returns self.step(np.array([0, 0, 0, 0]))[0].
  constexpr std::array<float, 4> kZero{};
  advance(kZero, obs);
}

void BipedalWalker::set_state(std::span<const double>, std::span<float>) {
  throw std::invalid_argument(
      id() + ": the physical state (random terrain, five Box2D bodies, joints and contacts) "
             "cannot be set from a list of numbers; start episodes with reset(seed)");
}

StepResult BipedalWalker::step(std::span<const float> action, std::span<float> obs) {
  if (!started_) throw std::logic_error(id() + ": step() before reset()");
  check_span_size(id(), "action", action.size(), 4);
  check_span_size(id(), "observation", obs.size(), 24);
  StepResult result = advance(action, obs);
  // TimeLimit wrapper: truncated = elapsed_steps >= max_episode_steps.
  ++elapsed_steps_;
  result.truncated = elapsed_steps_ >= max_episode_steps();
  return result;
}

StepResult BipedalWalker::advance(std::span<const float> action, std::span<float> obs) {
  // BipedalWalker.step with control_speed = False: speed SPEED * sign(a), torque
  // MOTORS_TORQUE * clip(|a|, 0, 1), each computed in float64 and stored as float32.
  for (int j = 0; j < 4; ++j) {
    const double a = action[j];
    const double speed = j % 2 == 0 ? kSpeedHip : kSpeedKnee;
    set_motor(joints_[j], static_cast<float>(speed * sign(a)),
              static_cast<float>(kMotorsTorque * clip01(std::abs(a))));
  }
  b2World& world = physics_->world;
  world.Step(1.0f / kFps, 6 * 30, 2 * 30);

  const b2Vec2 pos = hull_->GetPosition();
  const b2Vec2 vel = hull_->GetLinearVelocity();
  for (int i = 0; i < 10; ++i) {
    Physics::LidarRay& ray = physics_->lidar[i];
    ray.fraction = 1.0f;
    ray.p1 = pos;
    ray.p2 = vec(pos.x + std::sin(1.5 * i / 10.0) * kLidarRange,
                 pos.y - std::cos(1.5 * i / 10.0) * kLidarRange);
    world.RayCast(&ray, ray.p1, ray.p2);
  }

  const double angle = hull_->GetAngle();
  const auto joint_angle = [&](int j) { return static_cast<double>(joints_[j]->GetJointAngle()); };
  const auto joint_speed = [&](int j) { return static_cast<double>(joints_[j]->GetJointSpeed()); };
  obs[0] = static_cast<float>(angle);
  obs[1] = static_cast<float>(2.0 * hull_->GetAngularVelocity() / kFps);
  obs[2] = static_cast<float>(0.3 * vel.x * (kViewportW / kScale) / kFps);
  obs[3] = static_cast<float>(0.3 * vel.y * (kViewportH / kScale) / kFps);
  obs[4] = static_cast<float>(joint_angle(0));
  obs[5] = static_cast<float>(joint_speed(0) / kSpeedHip);
  obs[6] = static_cast<float>(joint_angle(1) + 1.0);
  obs[7] = static_cast<float>(joint_speed(1) / kSpeedKnee);
  obs[8] = ground_contact_[1] ? 1.0f : 0.0f;
  obs[9] = static_cast<float>(joint_angle(2));
  obs[10] = static_cast<float>(joint_speed(2) / kSpeedHip);
  obs[11] = static_cast<float>(joint_angle(3) + 1.0);
  obs[12] = static_cast<float>(joint_speed(3) / kSpeedKnee);
  obs[13] = ground_contact_[3] ? 1.0f : 0.0f;
  for (int i = 0; i < 10; ++i) obs[14 + i] = physics_->lidar[i].fraction;

  scroll_ = pos.x - kViewportW / kScale / 5;
  // "moving forward is a way to receive reward (normalized to get 300 on completion)";
  // "keep head straight".
  double shaping = 130 * static_cast<double>(pos.x) / kScale;
  shaping -= 5.0 * std::abs(angle);

  StepResult result;
  double reward = 0;
  if (has_prev_shaping_) reward = shaping - prev_shaping_;
  prev_shaping_ = shaping;
  has_prev_shaping_ = true;
  // "normalized to about -50.0 using heuristic": 0.00035 * MOTORS_TORQUE per unit of |a|,
  // float64 as with NumPy 1.x (NumPy 2 would compute this term in float32).
  torque_cost_ = 0.0;
  for (int j = 0; j < 4; ++j) {
    const double cost = 0.00035 * kMotorsTorque * clip01(std::abs(static_cast<double>(action[j])));
    reward -= cost;
    torque_cost_ += cost;
  }
  if (game_over_ || pos.x < 0) {
    reward = -100;
    result.terminated = true;
  }
  if (pos.x > (kTerrainLength - kTerrainGrass) * kTerrainStep) result.terminated = true;
  result.reward = reward;
  return result;
}

void BipedalWalker::render(Canvas& canvas) const {
  if (!started_) throw std::logic_error(id() + ": render() before reset()");
  // BipedalWalker.render draws on a surface VIEWPORT_W + max(0, scroll) * SCALE pixels wide
  // (pygame truncates to an integer) and returns its last VIEWPORT_W columns, so the window
  // starts at floor(max(0, scroll) * SCALE) pixels. Pixel sizes scale with the canvas.
  const double scale = canvas.width() / (kViewportW / kScale);
  const double px = scale / kScale;  // one of Gymnasium's pixels, in canvas pixels
  const double view_x0 = std::floor(std::max(0.0, scroll_) * kScale) / kScale;
  canvas.set_view(view_x0, 0.0, scale);
  canvas.clear(kBlack);  // pygame.Surface starts black

  draw_scenery(canvas, view_x0);
  // self.lidar_render = (self.lidar_render + 1) % 100 per render call, zeroed by reset; here
  // one frame per step: ray i < 10, then rays 9..0 (Python's lidar[len - i - 1]).
  const int lidar_frame = (elapsed_steps_ + 1) % 100;
  if (lidar_frame < 20) {
    const auto& ray = physics_->lidar[lidar_frame < 10 ? lidar_frame : 19 - lidar_frame];
    canvas.draw_line({ray.p1.x, ray.p1.y}, {ray.p2.x, ray.p2.y}, kLidar, px);
  }
  draw_bodies(canvas, px);
  draw_flag(canvas, px);
}

void BipedalWalker::draw_scenery(Canvas& canvas, double view_x0) const {
  const double view_w = kViewportW / kScale;
  const double view_h = kViewportH / kScale;
  // The sky spans the whole window: from its left edge (pygame fills edge pixels, our
  // pixel-centre rule would leave the first column black when scroll has a fraction).
  const std::array<Point, 4> sky{Point{view_x0, 0}, Point{scroll_ + view_w, 0},
                                 Point{scroll_ + view_w, view_h}, Point{view_x0, view_h}};
  canvas.fill_polygon(sky, kSky);

  for (const Cloud& cloud : clouds_) {  // parallax: clouds move at half the scroll
    if (cloud.x2 < scroll_ / 2) continue;
    if (cloud.x1 > scroll_ / 2 + view_w) continue;
    std::array<Point, 5> poly;
    for (int k = 0; k < 5; ++k) poly[k] = {cloud.points[k][0] + scroll_ / 2, cloud.points[k][1]};
    canvas.fill_polygon(poly, kCloud);
  }

  for (int i = 0; i < kTerrainLength - 1; ++i) {  // self.terrain_poly: ground down to y = 0
    const double x0 = terrain_x_[i], x1 = terrain_x_[i + 1];
    if (x1 < scroll_) continue;
    if (x0 > scroll_ + view_w) continue;
    const std::array<Point, 4> poly{Point{x0, terrain_y_[i]}, Point{x1, terrain_y_[i + 1]},
                                    Point{x1, 0}, Point{x0, 0}};
    canvas.fill_polygon(poly, kTerrainFill);
  }
}

void BipedalWalker::draw_bodies(Canvas& canvas, double px) const {
  // self.drawlist = terrain (reversed) + legs + [hull].
  for (const TerrainBody& t : terrain_bodies_) {
    draw_body(canvas, t.body, rgb(t.color1), rgb(t.color2), px);
  }
  for (int k = 0; k < 4; ++k) {
    const int i = k < 2 ? -1 : +1;  // legs[0..1] were made with i = -1, legs[2..3] with +1
    const Rgb color1{static_cast<uint8_t>(153 - i * 25), static_cast<uint8_t>(76 - i * 25),
                     static_cast<uint8_t>(127 - i * 25)};
    const Rgb color2{static_cast<uint8_t>(102 - i * 25), static_cast<uint8_t>(51 - i * 25),
                     static_cast<uint8_t>(76 - i * 25)};
    draw_body(canvas, legs_[k], color1, color2, px);
  }
  draw_body(canvas, hull_, kHull1, kHull2, px);
}

void BipedalWalker::draw_flag(Canvas& canvas, double px) const {
  // The flag: a 50-pixel pole at x = 3 terrain steps on TERRAIN_HEIGHT, a 25 x 10 pixel
  // pennant (230, 51, 0) outlined in black.
  const double flag_x = kTerrainStep * 3;
  const double flag_y1 = kTerrainHeight;
  const double flag_y2 = flag_y1 + 50 / kScale;
  canvas.draw_line({flag_x, flag_y1}, {flag_x, flag_y2}, kBlack, px);
  const std::array<Point, 4> pennant{Point{flag_x, flag_y2}, Point{flag_x, flag_y2 - 10 / kScale},
                                     Point{flag_x + 25 / kScale, flag_y2 - 5 / kScale},
                                     Point{flag_x, flag_y2}};
  canvas.fill_polygon(std::span<const Point>(pennant.data(), 3), kFlag);
  canvas.draw_polyline(pennant, kBlack, px);
}

}  // namespace polyak
