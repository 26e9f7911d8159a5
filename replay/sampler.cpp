#include "replay/sampler.h"

#include <cstring>
#include <numeric>

#include "common/clock.h"
#include "common/wire.h"
#include "polyak/proto/replay.capnp.h"

namespace polyak::replay {

ReplaySampler::ReplaySampler(zmq::context_t& context, const SamplerOptions& o)
    : options_(o), ready_(o.endpoints.size()), shard_inserts_(o.endpoints.size(), 0),
      shard_size_(o.endpoints.size(), 0) {
  if (o.endpoints.empty() || o.endpoints.size() != o.shard_batch.size()) {
    throw std::invalid_argument("replay sampler needs one batch share per shard endpoint");
  }
  for (const auto& endpoint : o.endpoints) {
    auto& s = sockets_.emplace_back(context, zmq::socket_type::dealer);
    bus::configure_socket(s, 1000, 1000);
    bus::connect(s, endpoint);
  }
  for (auto& s : sockets_) poll_items_.push_back({s.handle(), 0, ZMQ_POLLIN, 0});
  for (size_t shard = 0; shard < sockets_.size(); ++shard) {
    for (int i = 0; i < o.prefetch; ++i) request(int(shard));
  }
}

void ReplaySampler::request(int shard) {
  capnp::MallocMessageBuilder message(request_scratch_.first_segment());
  auto s = message.initRoot<proto::ReplayRequest>().initSample();
  s.setRequestId(next_request_id_++);
  s.setBatchSize(uint32_t(options_.shard_batch[shard]));
  auto frame = bus::to_frame(message);
  if (!sockets_[shard].send(frame, zmq::send_flags::dontwait)) {
    throw std::runtime_error("cannot queue a sample request to replay shard " + std::to_string(shard));
  }
}

void ReplaySampler::receive(int shard) {
  zmq::message_t frame;
  while (sockets_[shard].recv(frame, zmq::recv_flags::dontwait)) {
    auto message = std::make_unique<bus::InboundMessage>(std::move(frame));
    const bool is_sample = bus::decode([&] {
      auto reply = message->root<proto::ReplayReply>();
      if (reply.isError()) {
        throw std::runtime_error("replay shard " + std::to_string(shard) + " refused a sample request: " +
                                 reply.getError().getReason().cStr());
      }
      if (reply.isStats()) {
        shard_inserts_[shard] = reply.getStats().getInserts();
        shard_size_[shard] = reply.getStats().getSize();
        return false;
      }
      if (!reply.isSample()) throw bus::BadMessage("expected a sample reply");
      auto s = reply.getSample();
      const std::string problem = wire::check_batch(s.getBatch(), uint32_t(options_.obs_dim),
                                                    uint32_t(options_.action_dim),
                                                    uint32_t(options_.shard_batch[shard]));
      if (!problem.empty()) throw bus::BadMessage("sample reply from shard " + std::to_string(shard) + ": " + problem);
      if (s.getBatch().getCount() != uint32_t(options_.shard_batch[shard])) {
        throw bus::BadMessage("sample reply from shard " + std::to_string(shard) + " has the wrong count");
      }
      shard_inserts_[shard] = s.getShardInserts();
      shard_size_[shard] = s.getShardSize();
      return true;
    });
    if (is_sample) ready_[shard].push_back(std::move(message));
  }
}

bool ReplaySampler::next(Batch& out, int timeout_ms) {
  const double start = now_seconds();
  const double deadline = start + timeout_ms * 1e-3;
  for (;;) {
    bool complete = true;
    for (size_t shard = 0; shard < sockets_.size(); ++shard) {
      if (ready_[shard].empty()) receive(int(shard));
      complete = complete && !ready_[shard].empty();
    }
    if (complete) break;
    const double left = deadline - now_seconds();
    if (left <= 0) {
      waited_s_ += now_seconds() - start;
      return false;
    }
    bus::poll(poll_items_.data(), poll_items_.size(), int(left * 1e3) + 1);
  }
  waited_s_ += now_seconds() - start;

  const int od = options_.obs_dim, ad = options_.action_dim;
  int column = 0;
  for (size_t shard = 0; shard < sockets_.size(); ++shard) {
    auto message = std::move(ready_[shard].front());
    ready_[shard].pop_front();
    auto b = message->root<proto::ReplayReply>().getSample().getBatch();
    const int n = int(b.getCount());
    // Transition-major arrays are exactly column-major (dim x n) matrices.
    std::memcpy(out.obs.col(column).data(), wire::floats(b.getObservations()).data(), sizeof(float) * n * od);
    std::memcpy(out.next_obs.col(column).data(), wire::floats(b.getNextObservations()).data(), sizeof(float) * n * od);
    std::memcpy(out.actions.col(column).data(), wire::floats(b.getActions()).data(), sizeof(float) * n * ad);
    std::memcpy(out.rewards.data() + column, wire::floats(b.getRewards()).data(), sizeof(float) * n);
    std::memcpy(out.discounts.data() + column, wire::floats(b.getDiscounts()).data(), sizeof(float) * n);
    column += n;
    request(int(shard));
  }
  return true;
}

void ReplaySampler::request_stats() {
  for (auto& socket : sockets_) {
    capnp::MallocMessageBuilder message(64);
    message.initRoot<proto::ReplayRequest>().setStats();
    auto frame = bus::to_frame(message);
    (void)socket.send(frame, zmq::send_flags::dontwait);
  }
}

uint64_t ReplaySampler::env_steps() const {
  return std::accumulate(shard_inserts_.begin(), shard_inserts_.end(), uint64_t{0});
}
uint64_t ReplaySampler::replay_size() const {
  return std::accumulate(shard_size_.begin(), shard_size_.end(), uint64_t{0});
}

}  // namespace polyak::replay
