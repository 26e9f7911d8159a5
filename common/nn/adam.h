// The Adam optimiser on a flat parameter span (Kingma & Ba 2015, "Adam: A Method for
// Stochastic Optimization"), as PyTorch's torch.optim.Adam without weight decay or AMSGrad:
//   m <- b1 m + (1 - b1) g
//   v <- b2 v + (1 - b2) g^2
//   p <- p - lr (m / (1 - b1^t)) / (sqrt(v / (1 - b2^t)) + eps)
// with eps outside the square root, as PyTorch has it (the paper's "eps-hat" form).
#pragma once

#include <cstdint>
#include <span>

#include "common/nn/aligned_buffer.h"

namespace polyak::nn {

// Defaults are torch.optim.Adam's (also what TD3, Fujimoto et al. 2018, uses, except
// lr = 3e-4 in the authors' code). Hyperparameters are double: 1 - b2 stays exact enough.
struct AdamOptions {
  double learning_rate = 1e-3;  // step size, > 0 typically; must be >= 0
  double beta1 = 0.9;           // decay of the first moment, in [0, 1)
  double beta2 = 0.999;         // decay of the second moment, in [0, 1)
  double epsilon = 1e-8;        // added to sqrt(v-hat), >= 0
};

// Owns the moments of one parameter span. A value: copies are independent optimisers.
class Adam {
 public:
  // Moments start at zero and the step count at 0. Throws std::invalid_argument on a
  // negative size or options outside the ranges above.
  explicit Adam(int num_params, AdamOptions options = {});

  // One update of params from grads (both num_params() long, std::invalid_argument
  // otherwise). Vectorised; allocates nothing.
  void step(std::span<float> params, std::span<const float> grads);

  int num_params() const { return static_cast<int>(m_.size()); }
  const AdamOptions& options() const { return options_; }
  // Steps taken so far: t of the last update.
  int64_t step_count() const { return step_; }
  std::span<const float> first_moment() const { return m_.span(); }   // m
  std::span<const float> second_moment() const { return v_.span(); }  // v

  // Puts the optimiser back in a saved state, so that the next step() continues exactly as
  // the saved optimiser would have. Throws std::invalid_argument on sizes other than
  // num_params(), a negative step count or a negative (or NaN) second moment.
  void restore(int64_t step_count, std::span<const float> first_moment,
               std::span<const float> second_moment);

 private:
  AdamOptions options_;
  int64_t step_ = 0;
  AlignedBuffer<float> m_;
  AlignedBuffer<float> v_;
};

}  // namespace polyak::nn
