// The environments Polyak knows by their Gymnasium ids. A plain table behind two functions:
// nothing to register at start-up, no global mutable state.
#pragma once

#include <memory>
#include <string>
#include <string_view>
#include <vector>

#include "actor/env.h"

namespace polyak {

// A new environment with the Gymnasium id `id` (e.g. "Pendulum-v1"), time limit included.
// Throws std::invalid_argument naming the unknown id and the known ones.
std::unique_ptr<Env> make_env(std::string_view id);

// The ids make_env accepts, in a stable order.
std::vector<std::string> env_ids();

}  // namespace polyak
