// wrapped_spec (actor/envs/wrappers.h): in the spec library, which links no environment.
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

}  // namespace

EnvSpec wrapped_spec(const EnvSpec& inner, const WrapperOptions& o) {
  if (o.action_repeat < 1) refuse(inner, "action_repeat must be >= 1, got " + std::to_string(o.action_repeat));
  if (o.frame_stack < 1) refuse(inner, "frame_stack must be >= 1, got " + std::to_string(o.frame_stack));
  EnvSpec s = inner;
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

}  // namespace polyak
