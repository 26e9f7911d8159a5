#include "replay/writer.h"

#include <algorithm>
#include <spdlog/spdlog.h>

#include "common/clock.h"
#include "common/wire.h"
#include "polyak/proto/replay.capnp.h"

namespace polyak::replay {

ReplayWriter::ReplayWriter(zmq::context_t& context, const WriterOptions& o)
    : options_(o),
      in_flight_(o.endpoints.size(), 0),
      shard_inserts_(o.endpoints.size(), 0),
      obs_(size_t(o.send_batch) * o.obs_dim),
      actions_(size_t(o.send_batch) * o.action_dim),
      rewards_(o.send_batch),
      discounts_(o.send_batch),
      next_obs_(size_t(o.send_batch) * o.obs_dim),
      terminated_(o.send_batch),
      truncated_(o.send_batch),
      scratch_(size_t(o.send_batch) * (2 * o.obs_dim + o.action_dim + 4) * 4 + 1024) {
  if (o.endpoints.empty()) throw std::invalid_argument("replay writer needs at least one shard endpoint");
  for (const auto& endpoint : o.endpoints) {
    auto& s = sockets_.emplace_back(context, zmq::socket_type::dealer);
    bus::configure_socket(s, 1000, 1000);
    bus::connect(s, endpoint);
  }
  for (auto& s : sockets_) poll_items_.push_back({s.handle(), 0, ZMQ_POLLIN, 0});
  // Spread actors over shards so the first batches do not all go to shard 0.
  next_shard_ = int(o.actor_id % o.endpoints.size());
}

void ReplayWriter::add(const TransitionView& t) {
  const size_t i = size_t(buffered_), od = size_t(options_.obs_dim), ad = size_t(options_.action_dim);
  std::ranges::copy(t.observation, obs_.begin() + i * od);
  std::ranges::copy(t.next_observation, next_obs_.begin() + i * od);
  std::ranges::copy(t.action, actions_.begin() + i * ad);
  rewards_[i] = t.reward;
  discounts_[i] = t.discount;
  terminated_[i] = t.terminated;
  truncated_[i] = t.truncated;
  ++buffered_;
  if (blocked()) {
    wait(0);
  }
}

bool ReplayWriter::try_send(bool partial) {
  if (buffered_ == 0 || (!partial && buffered_ < options_.send_batch)) return false;
  if (in_flight_[next_shard_] >= options_.max_in_flight) return false;
  const uint32_t n = uint32_t(buffered_);
  capnp::MallocMessageBuilder message(scratch_.first_segment());
  auto b = message.initRoot<proto::ReplayRequest>().initInsert();
  b.setActorId(options_.actor_id);
  b.setSequence(sequence_);
  b.setCount(n);
  b.setObsDim(uint32_t(options_.obs_dim));
  b.setActionDim(uint32_t(options_.action_dim));
  // Only the n buffered transitions: the buffers hold a whole send_batch, and copy_into
  // writes all it is given (more than the list holds, for a partial batch).
  const size_t od = size_t(options_.obs_dim), ad = size_t(options_.action_dim);
  wire::copy_into(b.initObservations(n * options_.obs_dim), std::span<const float>(obs_).first(n * od));
  wire::copy_into(b.initActions(n * options_.action_dim), std::span<const float>(actions_).first(n * ad));
  wire::copy_into(b.initRewards(n), std::span<const float>(rewards_).first(n));
  wire::copy_into(b.initDiscounts(n), std::span<const float>(discounts_).first(n));
  wire::copy_into(b.initNextObservations(n * options_.obs_dim), std::span<const float>(next_obs_).first(n * od));
  auto term = b.initTerminated(n);
  auto trunc = b.initTruncated(n);
  for (uint32_t i = 0; i < n; ++i) {
    term.set(i, terminated_[i]);
    trunc.set(i, truncated_[i]);
  }
  auto frame = bus::to_frame(message);
  if (!sockets_[next_shard_].send(frame, zmq::send_flags::dontwait)) return false;
  ++in_flight_[next_shard_];
  ++sequence_;
  buffered_ = 0;
  next_shard_ = (next_shard_ + 1) % int(sockets_.size());
  return true;
}

void ReplayWriter::receive(int shard) {
  zmq::message_t frame;
  while (sockets_[shard].recv(frame, zmq::recv_flags::dontwait)) {
    bus::InboundMessage message(std::move(frame));
    bus::decode([&] {
      auto reply = message.root<proto::ReplayReply>();
      if (reply.isInsertAck()) {
        auto ack = reply.getInsertAck();
        in_flight_[shard] = std::max(0, in_flight_[shard] - 1);
        shard_inserts_[shard] = ack.getShardInserts();
      } else if (reply.isError()) {
        throw std::runtime_error("replay shard " + std::to_string(shard) + " rejected insert " +
                                 std::to_string(reply.getError().getSequence()) + ": " +
                                 reply.getError().getReason().cStr());
      } else {
        spdlog::warn("replay shard {} sent an unexpected reply; ignored", shard);
      }
    });
  }
}

void ReplayWriter::wait(int timeout_ms) {
  const double start = now_seconds();
  for (size_t i = 0; i < sockets_.size(); ++i) receive(int(i));
  if (try_send() || timeout_ms == 0) return;
  bus::poll(poll_items_.data(), poll_items_.size(), timeout_ms);
  for (size_t i = 0; i < sockets_.size(); ++i) receive(int(i));
  try_send();
  blocked_s_ += now_seconds() - start;
}

int ReplayWriter::in_flight() const {
  int n = 0;
  for (int f : in_flight_) n += f;
  return n;
}

void ReplayWriter::flush(const std::atomic<bool>& stop) {
  while (!stop.load() && (buffered_ > 0 || in_flight() > 0)) {
    for (size_t i = 0; i < sockets_.size(); ++i) receive(int(i));
    if (try_send(true)) continue;
    bus::poll(poll_items_.data(), poll_items_.size(), 20);
  }
}

}  // namespace polyak::replay
