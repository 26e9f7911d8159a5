#include "actor/n_step.h"

#include <algorithm>
#include <cstddef>
#include <stdexcept>
#include <string>

namespace polyak {
namespace {

// Checked before the members that size the buffers are made from them.
int checked_at_least_1(const char* name, int value) {
  if (value < 1) {
    throw std::invalid_argument(std::string("NStepAccumulator: ") + name + " must be >= 1, got " +
                                std::to_string(value));
  }
  return value;
}

double checked_gamma(double gamma) {
  if (!(gamma >= 0.0 && gamma <= 1.0)) {  // also refuses NaN
    throw std::invalid_argument("NStepAccumulator: gamma must be in [0, 1], got " +
                                std::to_string(gamma));
  }
  return gamma;
}

void check_size(const char* name, std::size_t got, int expected) {
  if (got != static_cast<std::size_t>(expected)) {
    throw std::invalid_argument(std::string("NStepAccumulator: ") + name + " has " +
                                std::to_string(got) + " values, expected " +
                                std::to_string(expected));
  }
}

}  // namespace

NStepAccumulator::NStepAccumulator(int n, double gamma, int obs_dim, int action_dim)
    : n_(checked_at_least_1("n", n)),
      gamma_(checked_gamma(gamma)),
      obs_dim_(checked_at_least_1("obs_dim", obs_dim)),
      action_dim_(checked_at_least_1("action_dim", action_dim)),
      gamma_pow_(static_cast<std::size_t>(n) + 1),
      obs_(static_cast<std::size_t>(n) * static_cast<std::size_t>(obs_dim)),
      actions_(static_cast<std::size_t>(n) * static_cast<std::size_t>(action_dim)),
      rewards_(static_cast<std::size_t>(n)) {
  gamma_pow_[0] = 1.0;
  for (int k = 1; k <= n; ++k) gamma_pow_[k] = gamma_pow_[k - 1] * gamma;
}

void NStepAccumulator::push(std::span<const float> obs, std::span<const float> action,
                            double reward, std::span<const float> next_obs) {
  check_size("obs", obs.size(), obs_dim_);
  check_size("action", action.size(), action_dim_);
  check_size("next_obs", next_obs.size(), obs_dim_);
  // count_ < n here: a full buffer was emitted from and popped by the previous add().
  const int slot = (head_ + count_) % n_;
  std::copy(obs.begin(), obs.end(), obs_.begin() + std::ptrdiff_t(slot) * obs_dim_);
  std::copy(action.begin(), action.end(), actions_.begin() + std::ptrdiff_t(slot) * action_dim_);
  rewards_[slot] = reward;
  ++count_;
}

replay::TransitionView NStepAccumulator::oldest(std::span<const float> next_obs, bool terminated,
                                                bool truncated) const {
  const int m = count_;
  double ret = 0.0;  // sum_{k<m} gamma^k r_{t+k}
  for (int k = 0; k < m; ++k) ret += gamma_pow_[k] * rewards_[(head_ + k) % n_];
  const double discount = terminated ? 0.0 : gamma_pow_[m];
  return {
      .observation = {&obs_[std::size_t(head_) * obs_dim_], std::size_t(obs_dim_)},
      .action = {&actions_[std::size_t(head_) * action_dim_], std::size_t(action_dim_)},
      .reward = static_cast<float>(ret),
      .discount = static_cast<float>(discount),
      .next_observation = next_obs,
      .terminated = terminated,
      .truncated = truncated,
  };
}

void NStepAccumulator::pop() {
  head_ = (head_ + 1) % n_;
  --count_;
}

}  // namespace polyak
