// `polyak replay-stats ENDPOINT`: asks a running shard for its counters.
#pragma once

#include <string>

namespace polyak::replay {

// Sends a stats request to the shard at `endpoint` and returns its counters, one
// "name: value" line each (every field of proto ReplayStats, in schema order). Throws
// std::invalid_argument for a malformed endpoint, std::runtime_error when no valid answer
// arrives within `timeout_ms` (naming the endpoint).
std::string query_stats(const std::string& endpoint, int timeout_ms);

}  // namespace polyak::replay
