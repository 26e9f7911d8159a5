#include "actor/envs/car_racing.h"

#include <box2d/box2d.h>

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>

#include "actor/envs/car_racing_view.h"
#include "actor/render/canvas.h"

// Box2D 2.3 (pybox2d, what Gymnasium runs) vs 2.4.1 (Debian, what this port uses), for what
// CarRacing touches: sensor contacts begin and end as in 2.3 (b2Contact::Update with
// b2TestOverlap); the revolute joint's limit and motor are solved differently in 2.4 (see
// lunar_lander.cpp), so the car's motion parts from Gymnasium's after a while; b2_aabbMultiplier
// (2 -> 4) changes only when contacts are created, not when they touch. Gymnasium keeps one
// world across episodes and destroys the bodies; this port builds a new world on reset: no
// body of the last episode survives either way, and the tiles, the car and their order of
// creation are the same.

namespace polyak {
namespace {

using G = CarRacingGeometry;
constexpr double kDt = 1.0 / CarRacing::kFps;  // 1.0 / FPS

const char* spec_id(const CarRacingOptions& o) { return o.continuous ? "CarRacing-v3" : "CarRacingDiscrete-v3"; }

}  // namespace

// What a body is, for the contact listener (Gymnasium looks for the attributes road_friction
// and tiles on the bodies' userData; the hull has none).
struct CarRacing::BodyTag {
  enum Kind { kTile, kWheel } kind;
  int index;
};

// FrictionDetector of car_racing.py: any contact with a tile repaints it in the road colour;
// a wheel touching a tile counts it for its friction, and the first touch of a tile pays
// 1000 / N and counts it as visited.
class CarRacing::FrictionDetector final : public b2ContactListener {
 public:
  explicit FrictionDetector(CarRacing& env) : env_(env) {}
  void BeginContact(b2Contact* contact) override { on_contact(contact, true); }
  void EndContact(b2Contact* contact) override { on_contact(contact, false); }

 private:
  static const BodyTag* tag(b2Fixture* f) {
    return reinterpret_cast<const BodyTag*>(f->GetBody()->GetUserData().pointer);
  }

  void on_contact(b2Contact* contact, bool begin) {
    const BodyTag* u1 = tag(contact->GetFixtureA());
    const BodyTag* u2 = tag(contact->GetFixtureB());
    const BodyTag* tile = nullptr;
    const BodyTag* obj = nullptr;
    if (u1 != nullptr && u1->kind == BodyTag::kTile) {
      tile = u1;
      obj = u2;
    }
    if (u2 != nullptr && u2->kind == BodyTag::kTile) {
      tile = u2;
      obj = u1;
    }
    if (tile == nullptr) return;
    const auto i = static_cast<std::size_t>(tile->index);
    env_.tile_color_[i] = env_.road_color_;  // inherit tile color from env
    if (obj == nullptr || obj->kind != BodyTag::kWheel) return;
    Car::Wheel& wheel = env_.car_->wheels()[static_cast<std::size_t>(obj->index)];
    if (begin) {
      wheel.road_tiles += 1;
      if (!env_.tile_visited_[i]) {
        env_.tile_visited_[i] = 1;
        const auto n = static_cast<double>(env_.track_.points.size());
        env_.reward_ += 1000.0 / n;
        env_.tile_visited_count_ += 1;
        // Lap is considered completed if enough % of the track was covered (see the header:
        // tile 0 is first visited on reset, so this never fires).
        if (tile->index == 0 && static_cast<double>(env_.tile_visited_count_) / n > env_.options_.lap_complete_percent) {
          env_.new_lap_ = true;
        }
      }
    } else {
      wheel.road_tiles -= 1;
    }
  }

  CarRacing& env_;
};

CarRacing::CarRacing(CarRacingOptions options)
    : options_(options),
      spec_(&env_spec(spec_id(options))),
      detector_(std::make_unique<FrictionDetector>(*this)),
      view_(std::make_unique<CarRacingView>()),
      pixels_(kObservationSize, 0) {
  if (!std::isfinite(options_.lap_complete_percent)) {
    throw std::invalid_argument("CarRacing-v3: lap_complete_percent must be finite (Gymnasium's default 0.95)");
  }
  init_colors();
}

CarRacing::~CarRacing() {
  if (world_) world_->SetContactListener(nullptr);
}

void CarRacing::init_colors() {
  // _init_colors without domain_randomize: the default colours. (With it, Gymnasium draws
  // from an unseeded generator here; every reset draws again, so only the reset's matter.)
  road_color_ = {102, 102, 102};
  bg_color_ = {102, 204, 102};
  grass_color_ = {102, 230, 102};
}

void CarRacing::reinit_colors() {
  for (double& c : road_color_) c = rng_.uniform(0, 210);
  for (double& c : bg_color_) c = rng_.uniform(0, 210);
  grass_color_ = bg_color_;
  grass_color_[static_cast<std::size_t>(rng_.integers(0, 3))] += 20;
}

void CarRacing::reset(std::optional<uint64_t> seed, std::span<float> obs) { reset(seed, true, obs); }

void CarRacing::reset(std::optional<uint64_t> seed, bool randomize_colors, std::span<float> obs) {
  check_span_size(id(), "observation", obs.size(), kObservationSize);
  start_episode(seed, randomize_colors);
  write_observation(obs);
}

void CarRacing::reset_bytes(std::optional<uint64_t> seed, std::span<uint8_t> obs) {
  check_span_size(id(), "observation", obs.size(), kObservationSize);
  start_episode(seed, true);
  std::ranges::copy(pixels_, obs.begin());
}

void CarRacing::start_episode(std::optional<uint64_t> seed, bool randomize_colors) {
  if (!options_.domain_randomize && !randomize_colors) {
    throw std::logic_error("CarRacing-v3: randomize=False needs domain_randomize=True (Gymnasium asserts it)");
  }
  if (seed) rng_ = np::Generator(*seed);
  reward_ = prev_reward_ = 0;
  tile_visited_count_ = 0;
  t_ = 0;
  new_lap_ = false;
  lap_finished_.reset();
  if (options_.domain_randomize && randomize_colors) reinit_colors();
  track_ = create_track(rng_, road_color_, &track_attempts_);
  build_world();
  advance({});  // return self.step(None)[0]
  elapsed_steps_ = 0;
}

void CarRacing::build_world() {
  if (world_) world_->SetContactListener(nullptr);  // no callbacks while the old world goes
  car_.reset();
  world_ = std::make_unique<b2World>(b2Vec2(0.0f, 0.0f));
  world_->SetContactListener(detector_.get());
  const std::size_t n = track_.points.size();
  tags_.clear();
  tags_.reserve(n + 4);
  tile_color_.assign(n, {});
  tile_visited_.assign(n, 0);
  // Tiles: static sensor bodies with the tile quad (fd_tile), in track order.
  for (const RoadPolygon& poly : track_.road_poly) {
    if (poly.tile < 0) continue;
    std::array<b2Vec2, 4> v;
    for (std::size_t k = 0; k < 4; ++k) v[k].Set(static_cast<float>(poly.vertices[k][0]), static_cast<float>(poly.vertices[k][1]));
    b2PolygonShape shape;
    shape.Set(v.data(), 4);
    b2FixtureDef fd;
    fd.shape = &shape;
    fd.isSensor = true;
    tags_.push_back({BodyTag::kTile, poly.tile});
    b2BodyDef def;  // static, at the origin
    def.userData.pointer = reinterpret_cast<uintptr_t>(&tags_.back());
    world_->CreateBody(&def)->CreateFixture(&fd);
    tile_color_[static_cast<std::size_t>(poly.tile)] = poly.color;
  }
  // The car on the first point, heading along it: Car(world, *track[0][1:4]).
  const TrackPoint& start = track_.points[0];
  car_ = std::make_unique<Car>(*world_, start.beta, start.x, start.y);
  for (int i = 0; i < 4; ++i) {
    tags_.push_back({BodyTag::kWheel, i});
    car_->wheels()[static_cast<std::size_t>(i)].body->GetUserData().pointer = reinterpret_cast<uintptr_t>(&tags_.back());
  }
}

StepResult CarRacing::step(std::span<const float> action, std::span<float> obs) {
  check_span_size(id(), "observation", obs.size(), kObservationSize);
  const StepResult r = step_episode(action);
  write_observation(obs);
  return r;
}

StepResult CarRacing::step_bytes(std::span<const float> action, std::span<uint8_t> obs) {
  check_span_size(id(), "observation", obs.size(), kObservationSize);
  const StepResult r = step_episode(action);
  std::ranges::copy(pixels_, obs.begin());
  return r;
}

StepResult CarRacing::step_episode(std::span<const float> action) {
  if (!car_) throw std::logic_error("CarRacing-v3: step() before reset()");
  check_span_size(id(), "action", action.size(), options_.continuous ? 3 : 1);
  if (options_.continuous) {
    for (float a : action) {
      if (!std::isfinite(a)) throw std::invalid_argument("CarRacing-v3: non-finite action (steer, gas, brake)");
    }
  } else if (!(action[0] >= 0 && action[0] < 5 && action[0] == std::floor(action[0]))) {
    throw std::invalid_argument("CarRacing-v3: the action " + std::to_string(action[0]) +
                                " is not in Discrete(5): 0 nothing, 1 right, 2 left, 3 gas, 4 brake");
  }
  StepResult r = advance(action);
  elapsed_steps_ += 1;
  if (!r.terminated && elapsed_steps_ >= max_episode_steps()) r.truncated = true;  // TimeLimit
  return r;
}

StepResult CarRacing::advance(std::span<const float> action) {
  const bool has_action = !action.empty();
  if (has_action) {
    if (options_.continuous) {
      car_->steer(-double(action[0]));
      car_->gas(double(action[1]));
      car_->brake(double(action[2]));
    } else {
      const int a = static_cast<int>(action[0]);
      car_->steer(-0.6 * (a == 1) + 0.6 * (a == 2));
      car_->gas(0.2 * (a == 3));
      car_->brake(0.8 * (a == 4));
    }
  }
  car_->step(kDt);
  world_->Step(static_cast<float>(kDt), 6 * 30, 2 * 30);
  t_ += kDt;

  CarRacingScene scene{&track_, tile_color_, bg_color_, grass_color_, car_.get(), t_};
  if (options_.exact_pixels) {
    view_->state_pixels_exact(scene, pixels_);
  } else {
    view_->state_pixels(scene, pixels_);
  }

  StepResult r;
  if (has_action) {  // the first step, without an action, is reset's
    reward_ -= 0.1;
    car_->reset_fuel_spent();  // fuel is not counted: the car should be faster
    r.reward = reward_ - prev_reward_;
    prev_reward_ = reward_;
    if (tile_visited_count_ == static_cast<int>(track_.points.size()) || new_lap_) {
      r.terminated = true;  // finishing the lap
      lap_finished_ = true;
    }
    const b2Vec2 p = car_->hull()->GetPosition();
    if (std::abs(double(p.x)) > G::kPlayfield || std::abs(double(p.y)) > G::kPlayfield) {
      r.terminated = true;
      lap_finished_ = false;
      r.reward = -100;
    }
  }
  return r;
}

void CarRacing::write_observation(std::span<float> obs) {
  for (std::size_t i = 0; i < pixels_.size(); ++i) obs[i] = static_cast<float>(pixels_[i]);
}

void CarRacing::set_state(std::span<const double>, std::span<float>) {
  throw std::invalid_argument(
      "CarRacing-v3 has no settable state: its state is a random track and a Box2D world; reproduce an "
      "episode from its seed and actions instead (polyak rollout --seed S --actions FILE)");
}

void CarRacing::render(Canvas& canvas) const {
  if (!car_) throw std::logic_error("CarRacing-v3: render() before reset()");
  if (canvas.width() != kVideoW || canvas.height() != kVideoH) {
    throw std::invalid_argument("CarRacing-v3: render() needs a 600 x 400 canvas");
  }
  CarRacingScene scene{&track_, tile_color_, bg_color_, grass_color_, car_.get(), t_};
  std::vector<uint8_t> rgb(static_cast<std::size_t>(kVideoW * kVideoH * 3));
  view_->rgb_array(scene, rgb);
  canvas.set_pixels(rgb);
}

}  // namespace polyak
