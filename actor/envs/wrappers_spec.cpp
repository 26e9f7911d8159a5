// wrapped_spec and the wrapped ids (actor/envs/wrappers.h): in the spec library, which links
// no environment.
#include <algorithm>
#include <charconv>
#include <cmath>
#include <stdexcept>
#include <string>
#include <vector>

#include "actor/envs/wrappers.h"

namespace polyak {
namespace {

bool is_byte_image(const Space& s) {
  return !s.is_discrete() && s.dtype == Dtype::kUint8 && (s.shape.size() == 2 || s.shape.size() == 3);
}

Space byte_image(std::vector<int> shape) {
  Space s;
  s.shape = std::move(shape);
  s.dtype = Dtype::kUint8;
  const int n = s.size();
  s.low.assign(static_cast<std::size_t>(n), 0.0f);
  s.high.assign(static_cast<std::size_t>(n), 255.0f);
  return s;
}

[[noreturn]] void refuse(const EnvSpec& inner, const std::string& what) {
  throw std::invalid_argument(inner.id + " (" + inner.observation.describe() + "): " + what);
}

// The shortest text that reads back as the same double.
std::string number(double v) {
  char buf[32];
  const auto [end, ec] = std::to_chars(buf, buf + sizeof buf, v);
  return std::string(buf, end);
}

// The CarRacing document's changes (wrappers.h): checked, named in the id, the 2-dim action,
// the wider reward range; no reward threshold (Gymnasium's 900 is for the unchanged task).
void apply_car_changes(const EnvSpec& inner, const WrapperOptions& o, EnvSpec& s) {
  if (!o.car_changes()) return;
  if (inner.id != "CarRacing-v3") {
    refuse(inner, "stall, grass and pedal are the CarRacing document's changes of CarRacing-v3 only");
  }
  if (o.stall_frames < 0) refuse(inner, "stall frames must be >= 0, got " + std::to_string(o.stall_frames));
  if (o.stall_frames > 0 && !(o.stall_speed > 0 && std::isfinite(o.stall_speed))) {
    refuse(inner, "a stall needs a speed > 0 (m/s), got " + number(o.stall_speed));
  }
  if (!std::isfinite(o.stall_penalty) || !(o.grass_penalty >= 0 && std::isfinite(o.grass_penalty))) {
    refuse(inner, "the stall penalty must be finite and the grass penalty finite and >= 0");
  }
  double low = s.step_reward ? s.step_reward->low : 0, high = s.step_reward ? s.step_reward->high : 0;
  if (o.stall_frames > 0) {
    s.id += "+stall" + std::to_string(o.stall_frames) + "_" + number(o.stall_speed) + "_" + number(o.stall_penalty);
    low += std::min(o.stall_penalty, 0.0);
    high += std::max(o.stall_penalty, 0.0);
  }
  if (o.grass_penalty > 0) {
    s.id += "+grass" + number(o.grass_penalty);
    low -= o.grass_penalty;
  }
  if (o.pedal) {
    s.id += "+pedal";
    s.action = Space({-1.0f, -1.0f}, {1.0f, 1.0f});
  }
  if (s.step_reward) s.step_reward = RewardRange{low, high};
  s.reward_threshold = std::nullopt;
}

}  // namespace

EnvSpec wrapped_spec(const EnvSpec& inner, const WrapperOptions& o) {
  if (o.action_repeat < 1) refuse(inner, "action_repeat must be >= 1, got " + std::to_string(o.action_repeat));
  if (o.frame_stack < 1) refuse(inner, "frame_stack must be >= 1, got " + std::to_string(o.frame_stack));
  EnvSpec s = inner;
  apply_car_changes(inner, o, s);
  if (o.action_repeat > 1) {
    s.id += "+repeat" + std::to_string(o.action_repeat);
    s.max_episode_steps = (inner.max_episode_steps + o.action_repeat - 1) / o.action_repeat;
    if (s.step_reward) s.step_reward = RewardRange{s.step_reward->low * o.action_repeat, s.step_reward->high * o.action_repeat};
  }
  if (o.grayscale) {
    const Space& in = s.observation;
    if (!(is_byte_image(in) && in.shape.size() == 3 && in.shape[2] == 3)) {
      refuse(inner, "grayscale needs an RGB image, a uint8 Box of shape (height, width, 3)");
    }
    s.observation = byte_image({in.shape[0], in.shape[1]});
    s.id += "+gray";
  }
  if (o.resize) {
    const auto [h, w] = *o.resize;
    if (h < 1 || w < 1) refuse(inner, "resize needs a height and width >= 1, got " + std::to_string(h) + " x " + std::to_string(w));
    if (!is_byte_image(s.observation)) refuse(inner, "resize needs an image, a uint8 Box of shape (height, width) or (height, width, channels)");
    std::vector<int> shape = s.observation.shape;
    shape[0] = h;
    shape[1] = w;
    s.observation = byte_image(shape);
    s.id += "+resize" + std::to_string(h) + "x" + std::to_string(w);
  }
  if (o.frame_stack > 1) {
    if (s.observation.is_discrete()) refuse(inner, "frame_stack needs a Box observation, not " + s.observation.describe());
    Space stacked = s.observation;
    stacked.shape.insert(stacked.shape.begin(), o.frame_stack);
    if (s.observation.shape.empty()) stacked.shape = {o.frame_stack, s.observation.size()};
    stacked.frames = o.frame_stack;
    stacked.low.clear();
    stacked.high.clear();
    for (int k = 0; k < o.frame_stack; ++k) {
      stacked.low.insert(stacked.low.end(), s.observation.low.begin(), s.observation.low.end());
      stacked.high.insert(stacked.high.end(), s.observation.high.begin(), s.observation.high.end());
    }
    s.observation = std::move(stacked);
    s.id += "+stack" + std::to_string(o.frame_stack);
  }
  return s;
}

namespace {

// The positive integer `digits` is made of, or 0.
int positive(std::string_view digits) {
  int v = 0;
  const auto [end, ec] = std::from_chars(digits.data(), digits.data() + digits.size(), v);
  return ec == std::errc() && end == digits.data() + digits.size() && v > 0 ? v : 0;
}

}  // namespace

WrappedId parse_wrapped_id(std::string_view id) {
  WrappedId out;
  std::size_t plus = id.find('+');
  out.inner = std::string(id.substr(0, plus));
  WrapperOptions& o = out.options;
  int stage = 0;  // the wrappers' order: 1 stall, 2 grass, 3 pedal, 4 repeat, 5 gray, 6 resize, 7 stack
  while (plus != std::string_view::npos) {
    const std::size_t next = id.find('+', plus + 1);
    const std::string_view part = id.substr(plus + 1, next == std::string_view::npos ? next : next - plus - 1);
    auto refuse_part = [&](const std::string& why) {
      throw std::invalid_argument("environment id '" + std::string(id) + "': '+" + std::string(part) + "' " + why +
                                  "; a wrapped id is <id>[+stallN_S_P][+grassP][+pedal][+repeatK][+gray][+resizeHxW][+stackK], in that order");
    };
    auto after = [&](std::string_view prefix) { return part.substr(prefix.size()); };
    int at = 0;
    auto real = [&](std::string_view text, double& out) {
      const auto [end, ec] = std::from_chars(text.data(), text.data() + text.size(), out);
      return ec == std::errc() && end == text.data() + text.size() && std::isfinite(out);
    };
    if (part.starts_with("stall")) {
      at = 1;
      const std::string_view args = after("stall");
      const std::size_t a = args.find('_'), b = a == std::string_view::npos ? a : args.find('_', a + 1);
      if (b == std::string_view::npos || (o.stall_frames = positive(args.substr(0, a))) < 1 ||
          !real(args.substr(a + 1, b - a - 1), o.stall_speed) || !real(args.substr(b + 1), o.stall_penalty)) {
        refuse_part("needs frames_speed_penalty, e.g. +stall100_0.5_-20");
      }
    } else if (part.starts_with("grass")) {
      at = 2;
      if (!real(after("grass"), o.grass_penalty) || !(o.grass_penalty > 0)) refuse_part("needs a penalty > 0, e.g. +grass0.05");
    } else if (part == "pedal") {
      at = 3;
      o.pedal = true;
    } else if (part.starts_with("repeat")) {
      at = 4;
      o.action_repeat = positive(after("repeat"));
      if (o.action_repeat < 2) refuse_part("needs a count >= 2");
    } else if (part == "gray") {
      at = 5;
      o.grayscale = true;
    } else if (part.starts_with("resize")) {
      at = 6;
      const std::string_view size = after("resize");
      const std::size_t x = size.find('x');
      const int h = x == std::string_view::npos ? 0 : positive(size.substr(0, x));
      const int w = x == std::string_view::npos ? 0 : positive(size.substr(x + 1));
      if (h < 1 || w < 1) refuse_part("needs a size HxW, each >= 1");
      o.resize = std::array<int, 2>{h, w};
    } else if (part.starts_with("stack")) {
      at = 7;
      o.frame_stack = positive(after("stack"));
      if (o.frame_stack < 2) refuse_part("needs a count >= 2");
    } else {
      refuse_part("is not a wrapper");
    }
    if (at <= stage) refuse_part("is out of order or repeated");
    stage = at;
    plus = next;
  }
  return out;
}

EnvSpec wrapped_env_spec(std::string_view id) {
  const WrappedId w = parse_wrapped_id(id);
  EnvSpec spec = wrapped_spec(env_spec(w.inner), w.options);
  if (spec.id != id) {  // e.g. a count with a leading zero
    throw std::invalid_argument("environment id '" + std::string(id) + "': write it as '" + spec.id + "'");
  }
  return spec;
}

WrapperOptions wrapper_options(const RunConfig& config) {
  const auto& w = config.wrappers;
  WrapperOptions o{.stall_frames = w.car_stall_frames,
                   .stall_speed = w.car_stall_speed,
                   .stall_penalty = w.car_stall_penalty,
                   .grass_penalty = w.car_grass_penalty,
                   .pedal = w.car_pedal,
                   .action_repeat = w.action_repeat,
                   .grayscale = w.grayscale,
                   .frame_stack = w.frame_stack};
  if (w.resize.size() == 2) o.resize = std::array<int, 2>{w.resize[0], w.resize[1]};
  return o;
}

EnvSpec run_env_spec(const RunConfig& config) {
  return wrapped_spec(env_spec(config.run.env), wrapper_options(config));
}

}  // namespace polyak
