#include "common/wire.h"

#include <cmath>

namespace polyak::wire {
namespace {

// Index of the first non-finite value, or -1.
long first_non_finite(std::span<const float> v) {
  for (size_t i = 0; i < v.size(); ++i) {
    if (!std::isfinite(v[i])) return static_cast<long>(i);
  }
  return -1;
}

std::string length_error(const char* field, size_t got, size_t want) {
  return std::string(field) + " has " + std::to_string(got) + " values, expected " + std::to_string(want);
}

}  // namespace

std::string check_batch(proto::TransitionBatch::Reader b, uint32_t obs_dim, uint32_t action_dim,
                        uint32_t max_count) {
  const uint64_t n = b.getCount();
  if (n == 0) return "count is 0, expected at least 1 transition";
  if (n > max_count) return "count " + std::to_string(n) + " exceeds the limit of " + std::to_string(max_count) + " transitions per batch";
  if (b.getObsDim() != obs_dim) return "obsDim " + std::to_string(b.getObsDim()) + " does not match this table's " + std::to_string(obs_dim);
  if (b.getActionDim() != action_dim) return "actionDim " + std::to_string(b.getActionDim()) + " does not match this table's " + std::to_string(action_dim);
  if (b.getObservations().size() != n * obs_dim) return length_error("observations", b.getObservations().size(), n * obs_dim);
  if (b.getNextObservations().size() != n * obs_dim) return length_error("nextObservations", b.getNextObservations().size(), n * obs_dim);
  if (b.getActions().size() != n * action_dim) return length_error("actions", b.getActions().size(), n * action_dim);
  if (b.getRewards().size() != n) return length_error("rewards", b.getRewards().size(), n);
  if (b.getDiscounts().size() != n) return length_error("discounts", b.getDiscounts().size(), n);
  if (b.getTerminated().size() != n) return length_error("terminated", b.getTerminated().size(), n);
  if (b.getTruncated().size() != n) return length_error("truncated", b.getTruncated().size(), n);

  struct Named { const char* name; std::span<const float> values; };
  for (const Named& f : {Named{"observations", floats(b.getObservations())},
                         Named{"nextObservations", floats(b.getNextObservations())},
                         Named{"actions", floats(b.getActions())},
                         Named{"rewards", floats(b.getRewards())},
                         Named{"discounts", floats(b.getDiscounts())}}) {
    if (long i = first_non_finite(f.values); i >= 0) {
      return std::string(f.name) + "[" + std::to_string(i) + "] is not finite (NaN or Inf)";
    }
  }
  const auto actions = floats(b.getActions());
  for (size_t i = 0; i < actions.size(); ++i) {
    if (actions[i] < -1.0f || actions[i] > 1.0f) return "actions[" + std::to_string(i) + "] = " + std::to_string(actions[i]) + " is outside the normalised range [-1, 1]";
  }
  const auto discounts = floats(b.getDiscounts());
  const auto terminated = b.getTerminated();
  for (size_t i = 0; i < n; ++i) {
    if (discounts[i] < 0.0f || discounts[i] > 1.0f) return "discounts[" + std::to_string(i) + "] = " + std::to_string(discounts[i]) + " is outside [0, 1]";
    if (terminated[i] && discounts[i] != 0.0f) return "transition " + std::to_string(i) + " is terminated but has discount " + std::to_string(discounts[i]) + " (must be 0)";
  }
  return "";
}

}  // namespace polyak::wire
