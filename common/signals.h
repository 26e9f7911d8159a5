// SIGINT/SIGTERM -> a stop flag that the role's main loop polls. The handler only stores
// to a lock-free atomic (async-signal-safe); each process installs it once in main().
#pragma once

#include <atomic>

namespace polyak {

// Installs handlers for SIGINT and SIGTERM (and ignores SIGPIPE); returns the flag they set.
const std::atomic<bool>& install_stop_signals();
// The signal that set the flag (0 if none).
int stop_signal();

}  // namespace polyak
