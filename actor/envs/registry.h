// Makes the environments of the spec registry (actor/envs/spec.h). A plain table behind one
// function: nothing to register at start-up, no global mutable state. Only the processes
// that step environments link this (and Box2D); the others read specs.
#pragma once

#include <memory>
#include <string_view>

#include "actor/envs/env.h"

namespace polyak {

// A new environment with the Gymnasium id `id` (e.g. "Pendulum-v1"), time limit included;
// its spec() is env_spec(id). Throws std::invalid_argument naming the unknown id and the
// known ones.
std::unique_ptr<Env> make_env(std::string_view id);

}  // namespace polyak
