// The car of CarRacing-v3: a port of Gymnasium 1.4.0's gymnasium/envs/box2d/car_dynamics.py
// (Oleg Klimov's top-down car, after Chris Campbell's iforce2d tutorial) on Box2D 2.4.1.
//
// A hull of four polygons and four wheels, each wheel a body of its own on a revolute joint
// (limits +-0.4 rad, a motor that turns the front wheels towards the steering target).
// Rear-wheel drive: gas spins the rear wheels up through ENGINE_POWER / (|omega| + 5); the
// brake slows every wheel by 15 rad/s times its amount and locks it at >= 0.9. Each wheel
// pushes the body with a force proportional to the difference between its rolling speed and
// its ground speed, forward and sideways, capped by the friction limit of what it stands on
// (road tiles: FRICTION_LIMIT, grass: 0.6 of it); the cap is where the car skids. The world
// has no gravity: a top view.
//
// Values follow Python's arithmetic: doubles, with Box2D's float32 wherever pybox2d hands a
// float32 over (joint angle, velocities, world vectors), products and sums in the order
// car_dynamics.py writes them (compiled with -ffp-contract=off).
#pragma once

#include <array>
#include <cstdint>

class b2World;
class b2Body;
class b2RevoluteJoint;

namespace polyak {

// One skid mark, as car_dynamics.py's Particle: a polyline of wheel positions (up to 30),
// black on the road, mud-coloured on grass. Only the human view draws them.
struct SkidMark {
  static constexpr int kMaxPoints = 30;
  std::array<std::array<double, 2>, kMaxPoints> points{};
  int size = 0;
  bool grass = false;
};

class Car {
 public:
  // car_dynamics.py module constants.
  static constexpr double kSize = 0.02;                                      // SIZE
  static constexpr double kEnginePower = 100000000 * kSize * kSize;          // ENGINE_POWER
  static constexpr double kWheelMomentOfInertia = 4000 * kSize * kSize;      // WHEEL_MOMENT_OF_INERTIA
  static constexpr double kFrictionLimit = 1000000 * kSize * kSize;          // FRICTION_LIMIT
  static constexpr double kWheelR = 27;                                      // WHEEL_R
  static constexpr double kWheelW = 14;                                      // WHEEL_W
  static constexpr int kMaxSkidMarks = 30;  // Car.particles = deque(maxlen=30)

  struct Wheel {
    b2Body* body = nullptr;
    b2RevoluteJoint* joint = nullptr;
    double wheel_rad = 0;   // front_k * WHEEL_R * SIZE
    double gas = 0;         // rear wheels only: ramps up by at most 0.1 a step
    double brake = 0;
    double steer = 0;       // front wheels: the target joint angle
    double phase = 0;       // wheel angle (radians), for drawing
    double omega = 0;       // angular velocity (rad/s)
    int road_tiles = 0;     // road tiles the wheel touches (Gymnasium's w.tiles)
    // Skid trace state (w.skid_start, w.skid_particle): a start point waiting for a second
    // one, and the mark being extended. The mark's length and surface are kept here, since
    // Gymnasium's wheel keeps extending its Particle even after the deque has dropped it.
    bool has_skid_start = false;
    std::array<double, 2> skid_start{};
    bool has_skid_mark = false;
    int skid_mark_size = 0;
    bool skid_mark_grass = false;
    int64_t skid_mark_serial = -1;  // which mark of the ring, while it is still there
  };

  // Car(world, init_angle, init_x, init_y): creates the hull, the wheels and their joints in
  // car_dynamics.py's order. The world must outlive the car's use; the car's bodies belong
  // to the world (destroyed with it).
  Car(b2World& world, double init_angle, double init_x, double init_y);

  // Controls (car_dynamics.py): gas clipped to [0, 1] and ramped on the rear wheels; brake and
  // steer unclipped, as Gymnasium passes them on.
  void gas(double gas);
  void brake(double b);
  void steer(double s);
  // Car.step(dt): steering motors, engine, brakes, tyre forces (before the world's step).
  void step(double dt);

  b2Body* hull() const { return hull_; }
  const std::array<Wheel, 4>& wheels() const { return wheels_; }
  std::array<Wheel, 4>& wheels() { return wheels_; }
  double fuel_spent() const { return fuel_spent_; }
  void reset_fuel_spent() { fuel_spent_ = 0; }

  // Skid marks, oldest first: i in [0, skid_mark_count()).
  int skid_mark_count() const { return skid_mark_count_; }
  const SkidMark& skid_mark(int i) const {
    return skid_marks_[static_cast<std::size_t>((skid_mark_first_ + i) % kMaxSkidMarks)];
  }

 private:
  // Appends a mark of two points (dropping the oldest of 30); returns its serial number.
  int64_t new_skid_mark(std::array<double, 2> a, std::array<double, 2> b, bool grass);
  // The ring slot holding mark `serial`, or nullptr once it was dropped.
  SkidMark* find_skid_mark(int64_t serial);

  b2Body* hull_ = nullptr;
  std::array<Wheel, 4> wheels_{};
  double fuel_spent_ = 0;
  std::array<SkidMark, kMaxSkidMarks> skid_marks_{};
  int skid_mark_first_ = 0, skid_mark_count_ = 0;
  std::array<int64_t, kMaxSkidMarks> skid_serial_{};  // serial of the mark in each slot
  int64_t next_serial_ = 0;
};

}  // namespace polyak
