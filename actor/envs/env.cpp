#include "actor/envs/env.h"

#include <stdexcept>

namespace polyak {

void Env::render(Canvas&) const { throw std::logic_error(id() + " has no renderer"); }

}  // namespace polyak
