#include "common/nn/polyak.h"

#include <Eigen/Core>

#include <stdexcept>
#include <string>

namespace polyak::nn {

void polyak_average(std::span<float> target, std::span<const float> source, float tau) {
  if (target.size() != source.size()) {
    throw std::invalid_argument("polyak_average: target has " + std::to_string(target.size()) +
                                " values, source " + std::to_string(source.size()));
  }
  if (!(tau >= 0.0f && tau <= 1.0f)) {
    throw std::invalid_argument("polyak_average: tau " + std::to_string(tau) +
                                " is not in [0, 1]");
  }
  const auto n = static_cast<Eigen::Index>(target.size());
  Eigen::Map<Eigen::ArrayXf> t(target.data(), n);
  const Eigen::Map<const Eigen::ArrayXf> s(source.data(), n);
  t = tau * s + (1.0f - tau) * t;
}

}  // namespace polyak::nn
