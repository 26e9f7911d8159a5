// Any bytes as an episode report to the learner: accepted within the run's limits, or
// refused with bus::BadMessage; never crashes.
#include <cmath>
#include <cstdint>
#include <cstdlib>

#include "learner/learner.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  // Two actors on Pendulum-v1 (time limit 200 steps), 20000 steps in all.
  const polyak::learner::EpisodeLimits limits{2, 200, 20000};
  try {
    polyak::bus::InboundMessage message(zmq::message_t(data, size));
    const auto e = polyak::learner::read_episode_report(message, limits);
    if (e.actor >= limits.actors || !std::isfinite(e.episode_return) || e.length == 0 ||
        e.length > limits.max_episode_steps || e.env_steps < e.length || e.env_steps > limits.total_env_steps) {
      std::abort();
    }
  } catch (const polyak::bus::BadMessage&) {
  }
  return 0;
}
