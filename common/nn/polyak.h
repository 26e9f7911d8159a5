// Polyak averaging of target networks (Polyak & Juditsky 1992; the soft target update of
// DDPG, Lillicrap et al. 2015, and TD3, Fujimoto et al. 2018, with tau = 0.005 in TD3).
#pragma once

#include <span>

namespace polyak::nn {

// target <- tau * source + (1 - tau) * target, element by element; tau = 1 copies, tau = 0
// leaves target as it is. Throws std::invalid_argument when the sizes differ or tau is not
// in [0, 1]. Vectorised; allocates nothing.
void polyak_average(std::span<float> target, std::span<const float> source, float tau);

}  // namespace polyak::nn
