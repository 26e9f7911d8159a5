#include "replay/transition.h"

#include <algorithm>
#include <cmath>

namespace polyak::replay {

FrameLayout frame_layout(const Space& space, int64_t capacity, int64_t frame_capacity, int send_batch, int n_step) {
  if (space.dtype != Dtype::kUint8) return {};
  const int stack = std::max(space.frames, 1);
  const int64_t per_message = int64_t(stack) + n_step;
  const int64_t derived = capacity + (capacity * per_message + send_batch - 1) / send_batch + 2 * stack * int64_t(send_batch);
  return {space.size() / stack, stack, frame_capacity > 0 ? frame_capacity : derived};
}

void set_importance_weights(Batch& batch, double beta) {
  const int b = int(batch.weights.size());
  double least = batch.min_probability > 0 ? batch.min_probability : 1.0;
  for (int i = 0; i < b; ++i) least = std::min(least, batch.probabilities[size_t(i)]);
  // (N P(i))^-beta / (N P_min)^-beta: the buffer's size cancels.
  for (int i = 0; i < b; ++i) batch.weights[i] = float(std::pow(least / batch.probabilities[size_t(i)], beta));
}

}  // namespace polyak::replay
