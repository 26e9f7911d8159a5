// Logging: spdlog, one logger per process, named after the role ("actor-0", "replay-1").
#pragma once

#include <spdlog/spdlog.h>

#include <string>

namespace polyak {

// Sets up the default logger: "[time] [role] [level] message" to stderr, and also to
// `file` when given. Level from POLYAK_LOG_LEVEL (trace|debug|info|warn|error; info).
void init_logging(const std::string& role, const std::string& file = "");

}  // namespace polyak
