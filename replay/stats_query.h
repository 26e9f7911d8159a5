// `polyak replay-stats ENDPOINT`: asks a running shard for its counters.
#pragma once

#include <string>

#include "common/config.h"

namespace polyak::replay {

// Sends a stats request to the shard at `endpoint` and returns its counters, one
// "name: value" line each (every field of proto ReplayStats, in schema order). Throws
// std::invalid_argument for a malformed endpoint, std::runtime_error when no valid answer
// arrives within `timeout_ms` (naming the endpoint).
// With a `config` whose security.curve is true, the request goes as a CURVE client with
// its security.client_key.
std::string query_stats(const std::string& endpoint, int timeout_ms, const RunConfig* config = nullptr);

}  // namespace polyak::replay
