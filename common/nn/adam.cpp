// GCC 12 flags its own AVX-512 intrinsics inlined by Eigen: see common/nn/gemm.cpp.
#if defined(__GNUC__) && !defined(__clang__) && __GNUC__ == 12
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#endif

#include "common/nn/adam.h"

#include <Eigen/Core>

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>

namespace polyak::nn {
namespace {

// Values per pass: the four 2 KiB slices of p, g, m and v stay in L1 between the three
// expressions below.
constexpr std::size_t kChunk = 512;

using ArrayMap = Eigen::Map<Eigen::ArrayXf>;
using ConstArrayMap = Eigen::Map<const Eigen::ArrayXf>;

void check_range(bool ok, const char* what) {
  if (!ok) throw std::invalid_argument(std::string("Adam: ") + what);
}

}  // namespace

Adam::Adam(int num_params, AdamOptions options) : options_(options) {
  check_range(num_params >= 0, "num_params must be >= 0");
  check_range(options.learning_rate >= 0.0 && std::isfinite(options.learning_rate),
              "learning_rate must be finite and >= 0");
  check_range(options.beta1 >= 0.0 && options.beta1 < 1.0, "beta1 must be in [0, 1)");
  check_range(options.beta2 >= 0.0 && options.beta2 < 1.0, "beta2 must be in [0, 1)");
  check_range(options.epsilon >= 0.0 && std::isfinite(options.epsilon),
              "epsilon must be finite and >= 0");
  m_ = AlignedBuffer<float>(static_cast<std::size_t>(num_params));
  v_ = AlignedBuffer<float>(static_cast<std::size_t>(num_params));
}

void Adam::step(std::span<float> params, std::span<const float> grads) {
  if (params.size() != m_.size() || grads.size() != m_.size()) {
    throw std::invalid_argument("Adam::step: " + std::to_string(params.size()) + " params and " +
                                std::to_string(grads.size()) + " grads for an optimiser of " +
                                std::to_string(m_.size()));
  }
  ++step_;
  // Scalars in double, as PyTorch computes them in Python floats, then used in float32.
  const double t = static_cast<double>(step_);
  const double bias_correction1 = 1.0 - std::pow(options_.beta1, t);
  const double bias_correction2 = 1.0 - std::pow(options_.beta2, t);
  const auto b1 = static_cast<float>(options_.beta1);
  const auto one_minus_b1 = static_cast<float>(1.0 - options_.beta1);
  const auto b2 = static_cast<float>(options_.beta2);
  const auto one_minus_b2 = static_cast<float>(1.0 - options_.beta2);
  const auto step_size = static_cast<float>(options_.learning_rate / bias_correction1);
  // PyTorch divides sqrt(v) by sqrt(bias_correction2); multiplying by the reciprocal saves a
  // division per value and differs from it by at most an ulp.
  const auto inv_bias_correction2_sqrt = static_cast<float>(1.0 / std::sqrt(bias_correction2));
  const auto eps = static_cast<float>(options_.epsilon);

  for (std::size_t begin = 0; begin < m_.size(); begin += kChunk) {
    const auto n = static_cast<Eigen::Index>(std::min(kChunk, m_.size() - begin));
    ArrayMap p(params.data() + begin, n);
    ConstArrayMap g(grads.data() + begin, n);
    ArrayMap m(m_.data() + begin, n);
    ArrayMap v(v_.data() + begin, n);
    m = b1 * m + one_minus_b1 * g;
    v = b2 * v + one_minus_b2 * g.square();
    p -= step_size * m / (v.sqrt() * inv_bias_correction2_sqrt + eps);
  }
}

void Adam::restore(int64_t step_count, std::span<const float> first_moment,
                   std::span<const float> second_moment) {
  check_range(step_count >= 0, "restore: step count must be >= 0");
  check_range(first_moment.size() == m_.size() && second_moment.size() == v_.size(),
              "restore: moment sizes differ from num_params");
  check_range(std::all_of(second_moment.begin(), second_moment.end(),
                          [](float x) { return x >= 0.0f; }),
              "restore: the second moment must be >= 0");
  step_ = step_count;
  std::copy(first_moment.begin(), first_moment.end(), m_.data());
  std::copy(second_moment.begin(), second_moment.end(), v_.data());
}

}  // namespace polyak::nn
