#include "common/wire.h"

#include <cmath>
#include <cstdio>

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

std::string number(double x) {
  char text[32];
  std::snprintf(text, sizeof text, "%.7g", x);
  return text;
}

// The first observation component of `values` beyond its column's bound, described, or "".
std::string check_observations(const char* field, std::span<const float> values, std::span<const float> bounds) {
  const size_t dim = bounds.size();
  for (size_t i = 0; i < values.size(); ++i) {
    const size_t column = i % dim;
    if (std::abs(values[i]) <= bounds[column]) continue;
    return std::string(field) + "[" + std::to_string(i) + "] (transition " + std::to_string(i / dim) + ", column " +
           std::to_string(column) + ") = " + number(values[i]) + " is beyond the bound |value| <= " +
           number(bounds[column]) + " (replay.max_abs_obs; 0 derives it from the environment's observation space)";
  }
  return "";
}

}  // namespace

std::string check_bounds(proto::TransitionBatch::Reader b, float max_abs_reward, std::span<const float> max_abs_obs) {
  const auto rewards = floats(b.getRewards());
  for (size_t i = 0; i < rewards.size(); ++i) {
    if (std::abs(rewards[i]) <= max_abs_reward) continue;
    return "rewards[" + std::to_string(i) + "] = " + number(rewards[i]) + " is beyond the bound |reward| <= " +
           number(max_abs_reward) + " (replay.max_abs_reward; 0 derives it from the environment's reward range)";
  }
  if (max_abs_obs.empty()) return "";
  if (b.getObsDim() != max_abs_obs.size()) {
    return "obsDim " + std::to_string(b.getObsDim()) + " does not match the " + std::to_string(max_abs_obs.size()) +
           " observation bounds";
  }
  if (auto problem = check_observations("observations", floats(b.getObservations()), max_abs_obs); !problem.empty()) {
    return problem;
  }
  return check_observations("nextObservations", floats(b.getNextObservations()), max_abs_obs);
}

namespace {

// The image part of check_batch: the frames and the indices naming them.
std::string check_frames(proto::TransitionBatch::Reader b, uint64_t n, uint32_t obs_dim, const FrameCheck& check) {
  const uint64_t frame_bytes = check.frame_bytes, max_frames = check.max_frames;
  if (b.getFramesZstd() && !check.compressed_allowed) return "framesZstd is set: compressed frames are not expected here";
  const uint64_t stack = obs_dim / frame_bytes;
  const uint64_t bytes = b.getFramesZstd() ? check.decompressed_bytes : b.getFrames().size(), m = bytes / frame_bytes;
  if (b.getObservations().size() != 0 || b.getNextObservations().size() != 0) {
    return "observations and nextObservations must be empty in a batch of image frames";
  }
  if (bytes % frame_bytes != 0 || m < 1 || m > max_frames) {
    return "frames are " + std::to_string(bytes) + " bytes; expected 1 to " + std::to_string(max_frames) +
           " whole frames of " + std::to_string(frame_bytes) + " bytes";
  }
  for (const auto& [name, list] : {std::pair{"observationFrames", b.getObservationFrames()},
                                   std::pair{"nextObservationFrames", b.getNextObservationFrames()}}) {
    if (list.size() != n * stack) return length_error(name, list.size(), n * stack);
    for (uint32_t i = 0; i < list.size(); ++i) {
      if (list[i] >= m) {
        return std::string(name) + "[" + std::to_string(i) + "] = " + std::to_string(list[i]) +
               " names no frame (the batch has " + std::to_string(m) + ")";
      }
    }
  }
  return "";
}

}  // namespace

std::string check_batch(proto::TransitionBatch::Reader b, uint32_t obs_dim, uint32_t action_dim, uint32_t max_count,
                        const FrameCheck& frames) {
  const uint32_t frame_bytes = frames.frame_bytes;
  const uint64_t n = b.getCount();
  if (n == 0) return "count is 0, expected at least 1 transition";
  if (n > max_count) return "count " + std::to_string(n) + " exceeds the limit of " + std::to_string(max_count) + " transitions per batch";
  if (b.getObsDim() != obs_dim) return "obsDim " + std::to_string(b.getObsDim()) + " does not match this table's " + std::to_string(obs_dim);
  if (b.getActionDim() != action_dim) return "actionDim " + std::to_string(b.getActionDim()) + " does not match this table's " + std::to_string(action_dim);
  if (b.getFrameBytes() != frame_bytes) {
    return frame_bytes == 0 ? "frameBytes is " + std::to_string(b.getFrameBytes()) + ": this table stores float observations, not frames"
                            : "frameBytes " + std::to_string(b.getFrameBytes()) + " does not match this table's frames of " + std::to_string(frame_bytes) + " bytes";
  }
  if (frame_bytes > 0) {
    if (std::string problem = check_frames(b, n, obs_dim, frames); !problem.empty()) return problem;
  } else {
    if (b.getFrames().size() != 0 || b.getFramesZstd()) return "a batch of float observations carries no frames";
    if (b.getObservations().size() != n * obs_dim) return length_error("observations", b.getObservations().size(), n * obs_dim);
    if (b.getNextObservations().size() != n * obs_dim) return length_error("nextObservations", b.getNextObservations().size(), n * obs_dim);
  }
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
