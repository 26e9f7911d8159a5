// Episode reports, actors -> learner (proto::EpisodeReport on PUSH/PULL): one per finished
// training episode. The learner logs them (episodes.csv, the episode/ curves); a report
// that cannot be decoded or claims the impossible is refused, counted and logged, never
// written.
#pragma once

#include <cstdint>
#include <functional>
#include <string>
#include <zmq.hpp>

#include "common/bus.h"
#include "common/log_limiter.h"
#include "common/security.h"

namespace polyak::learner {

// A finished episode as an actor reported it (proto::EpisodeReport), checked.
struct ReportedEpisode {
  uint32_t actor = 0;
  uint64_t env_steps = 0;       // the actor's steps so far, this episode included
  double episode_return = 0;
  uint32_t length = 0;
  uint64_t policy_version = 0;
  bool terminated = false;
  double blocked_s = 0;         // the actor's time waiting for replay so far
};

// What a report of this run can claim: actor ids are 0 .. actors - 1 (the evaluator runs
// inside the learner and reports nothing), an episode lasts 1 to max_episode_steps steps
// (the environment's time limit) and no actor takes more than total_env_steps.
struct EpisodeLimits {
  uint32_t actors = 0;
  uint32_t max_episode_steps = 0;
  uint64_t total_env_steps = 0;
};

// Decodes one EpisodeReport frame. Throws bus::BadMessage naming the problem for a
// malformed message, an actor id out of range, a NaN or infinite return, a length of 0 or
// beyond the time limit, env steps beyond the run's total or below the episode's length, or
// a blocked time that is negative or not finite.
ReportedEpisode read_episode_report(bus::InboundMessage& message, const EpisodeLimits& limits);

// The PULL socket the actors' reports arrive on.
class EpisodeReports {
 public:
  // Binds `endpoint`. Throws zmq::error_t if it cannot.
  EpisodeReports(zmq::context_t& context, const std::string& endpoint, bus::Security* security,
                 const EpisodeLimits& limits);

  // Calls `accept` for every valid report that has arrived; never blocks. Refused ones
  // are counted and logged (a warning each).
  void drain(const std::function<void(const ReportedEpisode&)>& accept);
  uint64_t rejected() const { return rejected_; }

 private:
  zmq::socket_t socket_;
  EpisodeLimits limits_;
  uint64_t rejected_ = 0;
  LogLimiter warnings_;  // anyone who reaches the port can send garbage as fast as they like
};

}  // namespace polyak::learner
