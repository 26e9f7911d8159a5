// Observation and action spaces, as Gymnasium's spaces describe them: a Space of elementwise
// bounds with a shape and a dtype (float32 vectors today, uint8 images next), or Discrete(n).
// Plain data with no dependencies: the environment registry, the replay shards, the config
// and the learner all read spaces without constructing an environment.
#pragma once

#include <cstdint>
#include <functional>
#include <numeric>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

namespace polyak {

// The element type of an observation: how it is stored in replay and sent on the wire.
enum class Dtype : uint8_t {
  kFloat32,
  kUint8,
};

inline std::string_view dtype_name(Dtype d) { return d == Dtype::kUint8 ? "uint8" : "float32"; }

struct Space {
  Space() = default;
  // A float32 Box of low.size() elements.
  Space(std::vector<float> low_, std::vector<float> high_) : low(std::move(low_)), high(std::move(high_)) {}

  // Box: one bound per element, row-major over `shape` (may be +-infinity for observations).
  std::vector<float> low;
  std::vector<float> high;
  std::vector<int> shape;       // empty: a vector of low.size() elements
  Dtype dtype = Dtype::kFloat32;
  int discrete_n = 0;           // > 0: Discrete(n), one integer in [0, n); low and high empty
  // > 1: the last `frames` values of an inner space, oldest first, along a new first axis of
  // `shape` (Gymnasium's FrameStackObservation: (frames, ...inner shape)).
  int frames = 1;

  bool is_discrete() const { return discrete_n > 0; }
  // Elements of one value: the product of the shape (1 for Discrete).
  int size() const {
    if (is_discrete()) return 1;
    if (shape.empty()) return static_cast<int>(low.size());
    return std::accumulate(shape.begin(), shape.end(), 1, std::multiplies<int>());
  }
  // "Box(float32, [3])", "Box(uint8, [96, 96, 3])", "Discrete(5)": for messages.
  std::string describe() const {
    if (is_discrete()) return "Discrete(" + std::to_string(discrete_n) + ")";
    std::string dims;
    for (int d : shape.empty() ? std::vector<int>{size()} : shape) dims += (dims.empty() ? "" : ", ") + std::to_string(d);
    return "Box(" + std::string(dtype_name(dtype)) + ", [" + dims + "])";
  }
};

}  // namespace polyak
