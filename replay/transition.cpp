#include "replay/transition.h"

#include <algorithm>
#include <cmath>

namespace polyak::replay {

void set_importance_weights(Batch& batch, double beta) {
  const int b = int(batch.weights.size());
  double least = batch.min_probability > 0 ? batch.min_probability : 1.0;
  for (int i = 0; i < b; ++i) least = std::min(least, batch.probabilities[size_t(i)]);
  // (N P(i))^-beta / (N P_min)^-beta: the buffer's size cancels.
  for (int i = 0; i < b; ++i) batch.weights[i] = float(std::pow(least / batch.probabilities[size_t(i)], beta));
}

}  // namespace polyak::replay
