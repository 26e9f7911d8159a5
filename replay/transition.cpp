#include "replay/transition.h"

#include <algorithm>
#include <cmath>

namespace polyak::replay {

void set_importance_weights(Batch& batch, double beta) {
  const double n = double(batch.replay_size);
  const int b = int(batch.weights.size());
  double largest = 0;
  for (int i = 0; i < b; ++i) {
    const double w = std::pow(n * batch.probabilities[size_t(i)], -beta);
    batch.weights[i] = float(w);
    largest = std::max(largest, w);
  }
  if (largest > 0) batch.weights /= float(largest);
}

}  // namespace polyak::replay
