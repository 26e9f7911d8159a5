#include "common/signals.h"

#include <csignal>

namespace polyak {
namespace {

std::atomic<bool> g_stop{false};  // process-wide by nature: signals are process-wide
volatile std::sig_atomic_t g_signal = 0;

void on_signal(int sig) {
  g_signal = sig;
  g_stop.store(true);
}

}  // namespace

const std::atomic<bool>& install_stop_signals() {
  struct sigaction sa{};
  sa.sa_handler = on_signal;
  sigemptyset(&sa.sa_mask);
  sigaction(SIGINT, &sa, nullptr);
  sigaction(SIGTERM, &sa, nullptr);
  std::signal(SIGPIPE, SIG_IGN);
  return g_stop;
}

int stop_signal() { return g_signal; }

}  // namespace polyak
