#include "actor/envs/car_dynamics.h"

#include <box2d/box2d.h>

#include <algorithm>
#include <cmath>
#include <vector>

namespace polyak {
namespace {

using Poly = std::vector<std::array<double, 2>>;

// car_dynamics.py: the hull's four polygons and the wheel positions, in car units (x SIZE).
const Poly kHullPoly1 = {{-60, +130}, {+60, +130}, {+60, +110}, {-60, +110}};
const Poly kHullPoly2 = {{-15, +120}, {+15, +120}, {+20, +20}, {-20, 20}};
const Poly kHullPoly3 = {{+25, +20}, {+50, -10}, {+50, -40}, {+20, -90},
                         {-20, -90}, {-50, -40}, {-50, -10}, {-25, +20}};
const Poly kHullPoly4 = {{-50, -120}, {+50, -120}, {+50, -90}, {-50, -90}};
constexpr std::array<std::array<double, 2>, 4> kWheelPos = {{{-55, +80}, {+55, +80}, {-55, -82}, {+55, -82}}};

// Wheel fixtures (Car.__init__): categoryBits 0x0020, maskBits 0x001, so wheels touch the road
// tiles (category 1) and not one another; the hull keeps the defaults.
constexpr uint16_t kWheelCategory = 0x0020;
constexpr uint16_t kWheelMask = 0x001;

double np_sign(double x) { return x > 0 ? 1.0 : (x < 0 ? -1.0 : 0.0); }

b2PolygonShape polygon(const Poly& poly, double scale) {
  std::vector<b2Vec2> v;
  for (const auto& p : poly) v.emplace_back(static_cast<float>(p[0] * scale), static_cast<float>(p[1] * scale));
  b2PolygonShape shape;
  shape.Set(v.data(), static_cast<int32>(v.size()));
  return shape;
}

}  // namespace

Car::Car(b2World& world, double init_angle, double init_x, double init_y) {
  b2BodyDef hull_def;
  hull_def.type = b2_dynamicBody;
  hull_def.position.Set(static_cast<float>(init_x), static_cast<float>(init_y));
  hull_def.angle = static_cast<float>(init_angle);
  hull_ = world.CreateBody(&hull_def);
  for (const Poly* poly : {&kHullPoly1, &kHullPoly2, &kHullPoly3, &kHullPoly4}) {
    b2PolygonShape shape = polygon(*poly, kSize);
    b2FixtureDef fd;
    fd.shape = &shape;
    fd.density = 1.0f;
    hull_->CreateFixture(&fd);
  }

  // WHEEL_POLY, with front_k = 1.0 for every wheel (car_dynamics.py computes
  // `1.0 if wy > 0 else 1.0`).
  const Poly wheel_poly = {{-kWheelW, +kWheelR}, {+kWheelW, +kWheelR}, {+kWheelW, -kWheelR}, {-kWheelW, -kWheelR}};
  constexpr double front_k = 1.0;
  for (std::size_t i = 0; i < wheels_.size(); ++i) {
    const double wx = kWheelPos[i][0], wy = kWheelPos[i][1];
    b2BodyDef def;
    def.type = b2_dynamicBody;
    def.position.Set(static_cast<float>(init_x + wx * kSize), static_cast<float>(init_y + wy * kSize));
    def.angle = static_cast<float>(init_angle);
    b2Body* body = world.CreateBody(&def);
    // (x * front_k * SIZE, y * front_k * SIZE), in that order.
    std::vector<b2Vec2> v;
    for (const auto& p : wheel_poly) {
      v.emplace_back(static_cast<float>(p[0] * front_k * kSize), static_cast<float>(p[1] * front_k * kSize));
    }
    b2PolygonShape shape;
    shape.Set(v.data(), static_cast<int32>(v.size()));
    b2FixtureDef fd;
    fd.shape = &shape;
    fd.density = 0.1f;
    fd.filter.categoryBits = kWheelCategory;
    fd.filter.maskBits = kWheelMask;
    fd.restitution = 0.0f;
    body->CreateFixture(&fd);

    Wheel& w = wheels_[i];
    w.body = body;
    w.wheel_rad = front_k * kWheelR * kSize;

    // revoluteJointDef(bodyA=hull, bodyB=w, localAnchorA=(wx*SIZE, wy*SIZE), localAnchorB=0,
    // motor and limits as below); pybox2d's keyword form leaves referenceAngle at 0.
    b2RevoluteJointDef rjd;
    rjd.bodyA = hull_;
    rjd.bodyB = body;
    rjd.localAnchorA.Set(static_cast<float>(wx * kSize), static_cast<float>(wy * kSize));
    rjd.localAnchorB.Set(0.0f, 0.0f);
    rjd.referenceAngle = 0.0f;
    rjd.enableMotor = true;
    rjd.enableLimit = true;
    rjd.maxMotorTorque = static_cast<float>(180 * 900 * kSize * kSize);
    rjd.motorSpeed = 0.0f;
    rjd.lowerAngle = -0.4f;
    rjd.upperAngle = +0.4f;
    w.joint = static_cast<b2RevoluteJoint*>(world.CreateJoint(&rjd));
  }
}

void Car::gas(double gas) {
  gas = std::clamp(gas, 0.0, 1.0);  // np.clip(gas, 0, 1) (NaN stays NaN in both)
  for (std::size_t i = 2; i < 4; ++i) {
    Wheel& w = wheels_[i];
    double diff = gas - w.gas;
    if (diff > 0.1) diff = 0.1;  // gradually increase, but stop immediately
    w.gas += diff;
  }
}

void Car::brake(double b) {
  for (Wheel& w : wheels_) w.brake = b;
}

void Car::steer(double s) {
  wheels_[0].steer = s;
  wheels_[1].steer = s;
}

void Car::step(double dt) {
  for (Wheel& w : wheels_) {
    // Steer each wheel: the motor turns towards the target, at most 3 rad/s.
    const double angle = w.joint->GetJointAngle();
    const double dir = np_sign(w.steer - angle);
    const double val = std::abs(w.steer - angle);
    w.joint->SetMotorSpeed(static_cast<float>(dir * std::min(50.0 * val, 3.0)));

    // Position => friction_limit: the road's (FRICTION_LIMIT * road_friction, which is 1.0 on
    // every tile) if the wheel touches a tile, else grass.
    const bool grass = w.road_tiles == 0;
    const double friction_limit = grass ? kFrictionLimit * 0.6 : kFrictionLimit * 1.0;

    // Force
    const b2Vec2 forw = w.body->GetWorldVector(b2Vec2(0.0f, 1.0f));
    const b2Vec2 side = w.body->GetWorldVector(b2Vec2(1.0f, 0.0f));
    const b2Vec2 v = w.body->GetLinearVelocity();
    const double vf = double(forw.x) * double(v.x) + double(forw.y) * double(v.y);  // forward speed
    const double vs = double(side.x) * double(v.x) + double(side.y) * double(v.y);  // side speed

    // Engine: the power goes into the wheel's rotational energy (+5: no division by zero).
    w.omega += dt * kEnginePower * w.gas / kWheelMomentOfInertia / (std::abs(w.omega) + 5.0);
    fuel_spent_ += dt * kEnginePower * w.gas;

    if (w.brake >= 0.9) {
      w.omega = 0;
    } else if (w.brake > 0) {
      constexpr double kBrakeForce = 15;  // radians per second
      const double bdir = -np_sign(w.omega);
      double bval = kBrakeForce * w.brake;
      if (std::abs(bval) > std::abs(w.omega)) bval = std::abs(w.omega);  // low speed => same as = 0
      w.omega += bdir * bval;
    }
    w.phase += w.omega * dt;

    const double vr = w.omega * w.wheel_rad;  // rotating wheel speed
    double f_force = -vf + vr;                // force direction is direction of speed difference
    double p_force = -vs;
    // Gymnasium's "random coefficient to cut oscillations in few steps".
    f_force *= 205000 * kSize * kSize;
    p_force *= 205000 * kSize * kSize;
    double force = std::sqrt(f_force * f_force + p_force * p_force);

    // Skid trace (drawn by the human view only).
    const b2Vec2 pos = w.body->GetPosition();
    const std::array<double, 2> here = {double(pos.x), double(pos.y)};
    if (std::abs(force) > 2.0 * friction_limit) {
      if (w.has_skid_mark && w.skid_mark_grass == grass && w.skid_mark_size < SkidMark::kMaxPoints) {
        if (SkidMark* mark = find_skid_mark(w.skid_mark_serial)) mark->points[static_cast<std::size_t>(mark->size++)] = here;
        ++w.skid_mark_size;
      } else if (!w.has_skid_start) {
        w.has_skid_start = true;
        w.skid_start = here;
      } else {
        w.skid_mark_serial = new_skid_mark(w.skid_start, here, grass);
        w.has_skid_mark = true;
        w.skid_mark_size = 2;
        w.skid_mark_grass = grass;
        w.has_skid_start = false;
      }
    } else {
      w.has_skid_start = false;
      w.has_skid_mark = false;
    }

    if (std::abs(force) > friction_limit) {
      f_force /= force;
      p_force /= force;
      force = friction_limit;  // Correct physics here
      f_force *= force;
      p_force *= force;
    }

    w.omega -= dt * f_force * w.wheel_rad / kWheelMomentOfInertia;

    w.body->ApplyForceToCenter(b2Vec2(static_cast<float>(p_force * double(side.x) + f_force * double(forw.x)),
                                      static_cast<float>(p_force * double(side.y) + f_force * double(forw.y))),
                               true);
  }
}

int64_t Car::new_skid_mark(std::array<double, 2> a, std::array<double, 2> b, bool grass) {
  int slot;
  if (skid_mark_count_ < kMaxSkidMarks) {
    slot = (skid_mark_first_ + skid_mark_count_) % kMaxSkidMarks;
    ++skid_mark_count_;
  } else {  // deque(maxlen=30).append drops the oldest
    slot = skid_mark_first_;
    skid_mark_first_ = (skid_mark_first_ + 1) % kMaxSkidMarks;
  }
  SkidMark& mark = skid_marks_[static_cast<std::size_t>(slot)];
  mark.points[0] = a;
  mark.points[1] = b;
  mark.size = 2;
  mark.grass = grass;
  skid_serial_[static_cast<std::size_t>(slot)] = next_serial_;
  return next_serial_++;
}

SkidMark* Car::find_skid_mark(int64_t serial) {
  for (int i = 0; i < skid_mark_count_; ++i) {
    const auto slot = static_cast<std::size_t>((skid_mark_first_ + i) % kMaxSkidMarks);
    if (skid_serial_[slot] == serial) return &skid_marks_[slot];
  }
  return nullptr;
}

}  // namespace polyak
