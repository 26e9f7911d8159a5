#include "learner/episode_reports.h"

#include <spdlog/spdlog.h>

#include <cmath>

#include "polyak/proto/episodes.capnp.h"

namespace polyak::learner {

ReportedEpisode read_episode_report(bus::InboundMessage& message, const EpisodeLimits& limits) {
  const ReportedEpisode e = bus::decode([&] {
    auto r = message.root<proto::EpisodeReport>();
    return ReportedEpisode{r.getActorId(), r.getEnvSteps(), r.getEpisodeReturn(), r.getLength(),
                           r.getPolicyVersion(), r.getTerminated(), r.getBlockedSeconds()};
  });
  const std::string of_actor = "episode report of actor " + std::to_string(e.actor);
  if (e.actor >= limits.actors) {
    throw bus::BadMessage(of_actor + ": actor id out of range; this run has actors 0 to " +
                          std::to_string(int64_t(limits.actors) - 1));
  }
  if (!std::isfinite(e.episode_return)) {
    throw bus::BadMessage(of_actor + ": return " + std::to_string(e.episode_return) + " is not finite");
  }
  if (!std::isfinite(e.blocked_s) || e.blocked_s < 0) {
    throw bus::BadMessage(of_actor + ": blocked time " + std::to_string(e.blocked_s) + " s is not a finite time >= 0");
  }
  if (e.length == 0 || e.length > limits.max_episode_steps) {
    throw bus::BadMessage(of_actor + ": length " + std::to_string(e.length) + " outside 1 to " +
                          std::to_string(limits.max_episode_steps) + " (the environment's time limit)");
  }
  if (e.env_steps < e.length || e.env_steps > limits.total_env_steps) {
    throw bus::BadMessage(of_actor + ": env steps " + std::to_string(e.env_steps) + " outside " +
                          std::to_string(e.length) + " (the episode's length) to " +
                          std::to_string(limits.total_env_steps) + " (the run's total)");
  }
  return e;
}

EpisodeReports::EpisodeReports(zmq::context_t& context, const std::string& endpoint, bus::Security* security,
                               const EpisodeLimits& limits)
    : socket_(context, zmq::socket_type::pull), limits_(limits) {
  bus::configure_socket(socket_, 1000, 10000);
  bus::bind(socket_, endpoint, security);
}

void EpisodeReports::drain(const std::function<void(const ReportedEpisode&)>& accept) {
  for (zmq::message_t frame; socket_.recv(frame, zmq::recv_flags::dontwait);) {
    try {
      bus::InboundMessage message(std::move(frame));
      accept(read_episode_report(message, limits_));
    } catch (const bus::BadMessage& e) {
      ++rejected_;
      if (warnings_.admit()) spdlog::warn("rejected an episode report ({} so far): {}", rejected_, e.what());
    }
  }
}

}  // namespace polyak::learner
