#include "actor/envs/wrappers.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>
#include <vector>

#include <box2d/box2d.h>

#include "actor/envs/car_racing.h"
#include "actor/envs/registry.h"

namespace polyak {
namespace {

// Owns the environment inside and has the wrapped spec; the rest is forwarded.
class Wrapper : public Env {
 public:
  Wrapper(std::unique_ptr<Env> inner, EnvSpec spec) : inner_(std::move(inner)), spec_(std::move(spec)) {}
  const EnvSpec& spec() const override { return spec_; }
  void set_state(std::span<const double>, std::span<float>) override {
    throw std::invalid_argument(id() + ": a wrapped environment has no settable state");
  }
  std::vector<std::string> state_names() const override { return {}; }
  std::array<int, 2> frame_size() const override { return inner_->frame_size(); }
  int render_fps() const override { return inner_->render_fps(); }
  void render(Canvas& canvas) const override { inner_->render(canvas); }

 protected:
  bool bytes() const { return observation_space().dtype == Dtype::kUint8; }
  std::unique_ptr<Env> inner_;
  EnvSpec spec_;
};

// The CarRacing document's changes (wrappers.h), around a CarRacing itself: its car's speed
// and wheel contacts are read after every frame.
class CarRacingChanges final : public Wrapper {
 public:
  CarRacingChanges(std::unique_ptr<Env> inner, EnvSpec spec, const WrapperOptions& o)
      : Wrapper(std::move(inner), std::move(spec)), car_(dynamic_cast<const CarRacing*>(inner_.get())), options_(o) {
    if (car_ == nullptr) throw std::invalid_argument(id() + ": the CarRacing changes wrap CarRacing-v3 itself");
  }
  void reset(std::optional<uint64_t> seed, std::span<float> obs) override {
    slow_frames_ = 0;
    inner_->reset(seed, obs);
  }
  void reset_bytes(std::optional<uint64_t> seed, std::span<uint8_t> obs) override {
    slow_frames_ = 0;
    inner_->reset_bytes(seed, obs);
  }
  StepResult step(std::span<const float> action, std::span<float> obs) override {
    return change(inner_->step(car_action(action), obs));
  }
  StepResult step_bytes(std::span<const float> action, std::span<uint8_t> obs) override {
    return change(inner_->step_bytes(car_action(action), obs));
  }

 private:
  // (steer, gas, brake) from the pedal action; the action itself without the pedal.
  std::span<const float> car_action(std::span<const float> action) {
    if (!options_.pedal) return action;
    check_span_size(id(), "action", action.size(), 2);
    three_ = {action[0], std::max(action[1], 0.0f), std::max(-action[1], 0.0f)};
    return three_;
  }
  StepResult change(StepResult r) {
    const Car& car = car_->car();
    bool on_road = false;
    for (const auto& wheel : car.wheels()) on_road = on_road || wheel.road_tiles > 0;
    if (!on_road) r.reward -= options_.grass_penalty;
    if (options_.stall_frames > 0) {
      const b2Vec2 v = car.hull()->GetLinearVelocity();
      slow_frames_ = std::hypot(double(v.x), double(v.y)) < options_.stall_speed ? slow_frames_ + 1 : 0;
      if (slow_frames_ >= options_.stall_frames && !r.terminated) {
        r.terminated = true;
        r.reward += options_.stall_penalty;
      }
    }
    return r;
  }

  const CarRacing* car_;
  WrapperOptions options_;
  int slow_frames_ = 0;
  std::array<float, 3> three_{};
};

void to_floats(std::span<const uint8_t> in, std::span<float> out) {
  for (std::size_t i = 0; i < in.size(); ++i) out[i] = float(in[i]);
}

// A uint8 image transformed frame by frame; the float interface gives its bytes as floats.
class ImageWrapper : public Wrapper {
 public:
  ImageWrapper(std::unique_ptr<Env> inner, EnvSpec spec)
      : Wrapper(std::move(inner), std::move(spec)), in_(std::size_t(inner_->observation_space().size())),
        out_(std::size_t(observation_space().size())) {}
  void reset(std::optional<uint64_t> seed, std::span<float> obs) override {
    check_span_size(id(), "observation", obs.size(), out_.size());
    reset_bytes(seed, out_);
    to_floats(out_, obs);
  }
  StepResult step(std::span<const float> action, std::span<float> obs) override {
    check_span_size(id(), "observation", obs.size(), out_.size());
    const StepResult r = step_bytes(action, out_);
    to_floats(out_, obs);
    return r;
  }
  void reset_bytes(std::optional<uint64_t> seed, std::span<uint8_t> obs) override {
    check_span_size(id(), "observation", obs.size(), out_.size());
    inner_->reset_bytes(seed, in_);
    transform(in_, obs);
  }
  StepResult step_bytes(std::span<const float> action, std::span<uint8_t> obs) override {
    check_span_size(id(), "observation", obs.size(), out_.size());
    const StepResult r = inner_->step_bytes(action, in_);
    transform(in_, obs);
    return r;
  }

 protected:
  virtual void transform(std::span<const uint8_t> in, std::span<uint8_t> out) const = 0;
  std::vector<uint8_t> in_, out_;
};

class Grayscale final : public ImageWrapper {
 public:
  using ImageWrapper::ImageWrapper;

 private:
  // np.sum(np.multiply(obs, [0.2125, 0.7154, 0.0721]), axis=-1).astype(np.uint8): three
  // products in doubles, added left to right, truncated.
  void transform(std::span<const uint8_t> in, std::span<uint8_t> out) const override {
    for (std::size_t i = 0; i < out.size(); ++i) {
      const double r = double(in[3 * i]) * 0.2125, g = double(in[3 * i + 1]) * 0.7154, b = double(in[3 * i + 2]) * 0.0721;
      out[i] = static_cast<uint8_t>((r + g) + b);
    }
  }
};

// Area averaging: along one axis, source cell s covers [s, s + 1); output cell d covers
// [d * scale, (d + 1) * scale), scale = in / out. Its weights are the overlaps / scale.
struct AreaTaps {
  struct Tap {
    int source;
    double weight;
  };
  std::vector<int> first;  // per output cell, its first tap; first[out] = taps.size()
  std::vector<Tap> taps;
};

AreaTaps area_taps(int in, int out) {
  AreaTaps t;
  const double scale = double(in) / double(out);
  for (int d = 0; d < out; ++d) {
    t.first.push_back(int(t.taps.size()));
    const double lo = d * scale, hi = std::min(double(in), (d + 1) * scale);
    for (int s = int(std::floor(lo)); s < in && s < hi; ++s) {
      const double overlap = std::min(hi, double(s + 1)) - std::max(lo, double(s));
      if (overlap > 1e-12) t.taps.push_back({s, overlap / scale});
    }
  }
  t.first.push_back(int(t.taps.size()));
  return t;
}

class Resize final : public ImageWrapper {
 public:
  Resize(std::unique_ptr<Env> inner, EnvSpec spec) : ImageWrapper(std::move(inner), std::move(spec)) {
    const auto& from = inner_->observation_space().shape;
    const auto& to = observation_space().shape;
    channels_ = from.size() == 3 ? from[2] : 1;
    in_w_ = from[1];
    rows_ = area_taps(from[0], to[0]);
    cols_ = area_taps(from[1], to[1]);
    row_.resize(std::size_t(to[1]) * std::size_t(channels_));
  }

 private:
  void transform(std::span<const uint8_t> in, std::span<uint8_t> out) const override {
    const std::size_t c = std::size_t(channels_), out_w = cols_.first.size() - 1, in_row = std::size_t(in_w_) * c;
    for (std::size_t y = 0; y + 1 < rows_.first.size(); ++y) {
      std::fill(row_.begin(), row_.end(), 0.0);
      for (int ty = rows_.first[y]; ty < rows_.first[y + 1]; ++ty) {
        const auto [sy, wy] = rows_.taps[std::size_t(ty)];
        const uint8_t* src = in.data() + std::size_t(sy) * in_row;
        for (std::size_t x = 0; x < out_w; ++x) {
          for (int tx = cols_.first[x]; tx < cols_.first[x + 1]; ++tx) {
            const auto [sx, wx] = cols_.taps[std::size_t(tx)];
            for (std::size_t k = 0; k < c; ++k) row_[x * c + k] += wy * wx * double(src[std::size_t(sx) * c + k]);
          }
        }
      }
      for (std::size_t i = 0; i < row_.size(); ++i) {
        out[y * row_.size() + i] = static_cast<uint8_t>(std::clamp(std::lround(row_[i]), 0L, 255L));
      }
    }
  }
  int channels_ = 1, in_w_ = 0;
  AreaTaps rows_, cols_;
  mutable std::vector<double> row_;
};

class ActionRepeat final : public Wrapper {
 public:
  ActionRepeat(std::unique_ptr<Env> inner, EnvSpec spec, int k) : Wrapper(std::move(inner), std::move(spec)), k_(k) {}
  // A video shows one frame a wrapped step, k of the inner's: it plays in real time at 1/k the rate.
  int render_fps() const override { return std::max(1, int(std::lround(double(inner_->render_fps()) / k_))); }
  void reset(std::optional<uint64_t> seed, std::span<float> obs) override { inner_->reset(seed, obs); }
  void reset_bytes(std::optional<uint64_t> seed, std::span<uint8_t> obs) override { inner_->reset_bytes(seed, obs); }
  StepResult step(std::span<const float> action, std::span<float> obs) override {
    return repeat([&] { return inner_->step(action, obs); });
  }
  StepResult step_bytes(std::span<const float> action, std::span<uint8_t> obs) override {
    return repeat([&] { return inner_->step_bytes(action, obs); });
  }

 private:
  template <class StepOnce>
  StepResult repeat(StepOnce step_once) {
    StepResult total;
    for (int i = 0; i < k_; ++i) {
      const StepResult r = step_once();
      total.reward += r.reward;
      total.terminated = r.terminated;
      total.truncated = r.truncated;
      if (r.terminated || r.truncated) break;
    }
    return total;
  }
  int k_;
};

// The last k observations, oldest first, in a ring of k frames; the float interface of a
// byte image gives the bytes as floats.
class FrameStack final : public Wrapper {
 public:
  FrameStack(std::unique_ptr<Env> inner, EnvSpec spec, int k)
      : Wrapper(std::move(inner), std::move(spec)), k_(k), n_(std::size_t(inner_->observation_space().size())) {
    if (bytes()) {
      byte_ring_.resize(n_ * std::size_t(k));
      byte_out_.resize(n_ * std::size_t(k));
    } else {
      float_ring_.resize(n_ * std::size_t(k));
    }
  }
  void reset(std::optional<uint64_t> seed, std::span<float> obs) override {
    check_span_size(id(), "observation", obs.size(), n_ * std::size_t(k_));
    if (bytes()) {
      reset_bytes(seed, byte_out_);
      to_floats(byte_out_, obs);
      return;
    }
    inner_->reset(seed, frame(float_ring_, 0));
    start(float_ring_, obs);
  }
  StepResult step(std::span<const float> action, std::span<float> obs) override {
    check_span_size(id(), "observation", obs.size(), n_ * std::size_t(k_));
    if (bytes()) {
      const StepResult r = step_bytes(action, byte_out_);
      to_floats(byte_out_, obs);
      return r;
    }
    head_ = (head_ + 1) % k_;
    const StepResult r = inner_->step(action, frame(float_ring_, head_));
    emit(float_ring_, obs);
    return r;
  }
  void reset_bytes(std::optional<uint64_t> seed, std::span<uint8_t> obs) override {
    check_span_size(id(), "observation", obs.size(), n_ * std::size_t(k_));
    inner_->reset_bytes(seed, frame(byte_ring_, 0));
    start(byte_ring_, obs);
  }
  StepResult step_bytes(std::span<const float> action, std::span<uint8_t> obs) override {
    check_span_size(id(), "observation", obs.size(), n_ * std::size_t(k_));
    head_ = (head_ + 1) % k_;
    const StepResult r = inner_->step_bytes(action, frame(byte_ring_, head_));
    emit(byte_ring_, obs);
    return r;
  }

 private:
  template <class T>
  std::span<T> frame(std::vector<T>& ring, int i) {
    return {ring.data() + std::size_t(i) * n_, n_};
  }
  // padding_type="reset": the first observation (in frame 0) fills every slot.
  template <class T>
  void start(std::vector<T>& ring, std::span<T> obs) {
    for (int i = 1; i < k_; ++i) std::ranges::copy(frame(ring, 0), frame(ring, i).begin());
    head_ = k_ - 1;  // any frame is the newest: they are all the same
    emit(ring, obs);
  }
  // Oldest first: the frame after the head, ..., the head.
  template <class T>
  void emit(std::vector<T>& ring, std::span<T> obs) {
    for (int i = 0; i < k_; ++i) {
      const auto f = frame(ring, (head_ + 1 + i) % k_);
      std::ranges::copy(f, obs.begin() + std::ptrdiff_t(std::size_t(i) * n_));
    }
  }
  int k_;
  std::size_t n_;
  int head_ = 0;
  std::vector<uint8_t> byte_ring_, byte_out_;
  std::vector<float> float_ring_;
};

}  // namespace

std::unique_ptr<Env> wrap_env(std::unique_ptr<Env> env, const WrapperOptions& o) {
  (void)wrapped_spec(env->spec(), o);  // every check first, nothing built on a refusal
  // Each wrapper around what is built so far, with the spec of that one wrapper over it.
  auto spec_of = [&](const WrapperOptions& only) { return wrapped_spec(env->spec(), only); };
  if (o.car_changes()) {
    EnvSpec spec = spec_of({.stall_frames = o.stall_frames,
                            .stall_speed = o.stall_speed,
                            .stall_penalty = o.stall_penalty,
                            .grass_penalty = o.grass_penalty,
                            .pedal = o.pedal});
    env = std::make_unique<CarRacingChanges>(std::move(env), std::move(spec), o);
  }
  if (o.action_repeat > 1) {
    EnvSpec spec = spec_of({.action_repeat = o.action_repeat});
    env = std::make_unique<ActionRepeat>(std::move(env), std::move(spec), o.action_repeat);
  }
  if (o.grayscale) {
    EnvSpec spec = spec_of({.grayscale = true});
    env = std::make_unique<Grayscale>(std::move(env), std::move(spec));
  }
  if (o.resize) {
    EnvSpec spec = spec_of({.resize = o.resize});
    env = std::make_unique<Resize>(std::move(env), std::move(spec));
  }
  if (o.frame_stack > 1) {
    EnvSpec spec = spec_of({.frame_stack = o.frame_stack});
    env = std::make_unique<FrameStack>(std::move(env), std::move(spec), o.frame_stack);
  }
  return env;
}

std::unique_ptr<Env> make_wrapped_env(std::string_view id) {
  (void)wrapped_env_spec(id);  // every check first
  const WrappedId w = parse_wrapped_id(id);
  return wrap_env(make_env(w.inner), w.options);
}

std::unique_ptr<Env> make_run_env(const RunConfig& config) {
  return wrap_env(make_env(config.run.env), wrapper_options(config));
}

}  // namespace polyak
