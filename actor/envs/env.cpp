#include "actor/envs/env.h"

#include <stdexcept>
#include <string>

namespace polyak {

void Env::render(Canvas&) const { throw std::logic_error(id() + " has no renderer"); }

void Env::reset_bytes(std::optional<uint64_t>, std::span<uint8_t>) {
  throw std::logic_error(id() + " observes " + observation_space().describe() + ", not bytes");
}

StepResult Env::step_bytes(std::span<const float>, std::span<uint8_t>) {
  throw std::logic_error(id() + " observes " + observation_space().describe() + ", not bytes");
}

void check_span_size(std::string_view env_id, const char* what, std::size_t got, std::size_t expected) {
  if (got != expected) {
    throw std::invalid_argument(std::string(env_id) + ": " + what + " has " + std::to_string(got) + " values, expected " +
                                std::to_string(expected));
  }
}

}  // namespace polyak
