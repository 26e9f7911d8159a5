// Typed access to the arrays inside Cap'n Proto messages, and validation of untrusted
// transition batches. Float lists are contiguous little-endian float32 on the wire, so
// they are viewed as spans (no per-element bounds checks, no copies).
#pragma once

#include <capnp/any.h>

#include <bit>
#include <cstring>
#include <span>
#include <stdexcept>
#include <string>

#include "polyak/proto/transitions.capnp.h"

namespace polyak::wire {

static_assert(std::endian::native == std::endian::little, "wire views assume little-endian");

inline std::span<const float> floats(capnp::List<float>::Reader list) {
  auto bytes = capnp::AnyList::Reader(list).getRawBytes();
  return {reinterpret_cast<const float*>(bytes.begin()), list.size()};
}

// Writable view of a list being built (it lives in the builder's own segment).
inline std::span<float> floats(capnp::List<float>::Builder list) {
  auto bytes = capnp::AnyList::Reader(list.asReader()).getRawBytes();
  return {const_cast<float*>(reinterpret_cast<const float*>(bytes.begin())), list.size()};
}

// The same views of a list of frame indices (image batches).
inline std::span<const uint32_t> indices(capnp::List<uint32_t>::Reader list) {
  auto bytes = capnp::AnyList::Reader(list).getRawBytes();
  return {reinterpret_cast<const uint32_t*>(bytes.begin()), list.size()};
}
inline std::span<uint32_t> indices(capnp::List<uint32_t>::Builder list) {
  auto bytes = capnp::AnyList::Reader(list.asReader()).getRawBytes();
  return {const_cast<uint32_t*>(reinterpret_cast<const uint32_t*>(bytes.begin())), list.size()};
}

// Fills a list being built; `values` must have exactly the list's length.
inline void copy_into(capnp::List<float>::Builder list, std::span<const float> values) {
  if (values.size() != list.size()) {
    throw std::logic_error("copy_into: " + std::to_string(values.size()) + " values for a list of " +
                           std::to_string(list.size()));
  }
  if (values.empty()) return;  // an empty vector's data() may be null: memcpy must not see it
  std::memcpy(floats(list).data(), values.data(), values.size_bytes());
}

// Checks an untrusted batch against the expected dimensions: array lengths match count
// and dims, every float is finite, actions lie in [-1, 1], discounts in [0, 1], and a
// terminated transition has discount 0. Returns "" when valid, else what is wrong.
// `max_count` bounds the transitions per batch.
struct FrameCheck {
  uint32_t frame_bytes = 0;  // > 0: image observations, frames of this many bytes (obs_dim a multiple)
  uint64_t max_frames = 0;   // 1 to this many frames a batch
  bool compressed_allowed = false;  // frames may come zstd-compressed (framesZstd)
  // Compressed frames: the bytes they decompressed to (the caller decompresses them first).
  uint64_t decompressed_bytes = 0;
};
// Images: every frame index names one of the batch's frames.
std::string check_batch(proto::TransitionBatch::Reader batch, uint32_t obs_dim, uint32_t action_dim,
                        uint32_t max_count, const FrameCheck& frames = {});

// Checks the magnitudes of a batch that passed check_batch (so its lengths are right and its
// floats finite): every |reward| <= max_abs_reward, and every |observation| and
// |next observation| component j <= max_abs_obs[j] (empty: observations unchecked). A finite
// but absurd value (3e38) would make the learner's losses overflow to Inf and then NaN.
// Returns "" when within bounds, else the field, the transition, the column, the value and
// the bound, and the config key that sets it. Allocates only to describe a refusal.
std::string check_bounds(proto::TransitionBatch::Reader batch, float max_abs_reward,
                         std::span<const float> max_abs_obs);

}  // namespace polyak::wire
