#include "replay/shard_server.h"

#include <spdlog/spdlog.h>

#include "common/clock.h"
#include "common/wire.h"

namespace polyak::replay {

ShardServer::ShardServer(zmq::context_t& context, const ShardOptions& o)
    : options_(o),
      socket_(context, zmq::socket_type::router),
      table_(o.capacity, o.obs_dim, o.action_dim),
      limiter_(o.samples_per_insert, o.min_size, o.error_buffer),
      rng_(o.seed),
      slots_(o.max_sample_batch),
      reply_scratch_(size_t(o.max_sample_batch) * (2 * o.obs_dim + o.action_dim + 4) * 4 + 4096),
      started_(now_seconds()) {
  bus::configure_socket(socket_, 10000, 10000);
  endpoint_ = bus::bind(socket_, o.endpoint);
}

void ShardServer::run(const std::atomic<bool>& stop) {
  zmq::pollitem_t item{socket_.handle(), 0, ZMQ_POLLIN, 0};
  while (!stop.load()) {
    bus::poll(&item, 1, 50);
    // Drain everything that arrived, then retry what the rate limiter parked.
    for (int i = 0; i < 1000; ++i) {
      zmq::message_t identity, frame;
      if (!socket_.recv(identity, zmq::recv_flags::dontwait)) break;
      if (!identity.more()) {
        ++counters_.rejected;  // a ROUTER always prefixes the identity; nothing to answer
        continue;
      }
      (void)socket_.recv(frame);
      if (frame.more()) {
        // Multi-part payloads are not part of the protocol: swallow the rest, answer once.
        zmq::message_t rest;
        while (frame.more() || rest.more()) {
          (void)socket_.recv(rest);
          if (!rest.more()) break;
        }
        ++counters_.rejected;
        reply_error(identity, "unknown", "multi-part message; the protocol is one frame per request");
        continue;
      }
      handle(std::move(identity), std::move(frame));
    }
    drain_pending();
  }
}

void ShardServer::handle(zmq::message_t identity, zmq::message_t frame) {
  std::unique_ptr<bus::InboundMessage> message;
  std::string kind = "unknown";
  try {
    message = std::make_unique<bus::InboundMessage>(std::move(frame));
    bus::decode([&] {
      auto request = message->root<proto::ReplayRequest>();
      switch (request.which()) {
        case proto::ReplayRequest::INSERT: {
          kind = "insert";
          auto batch = request.getInsert();
          const uint32_t actor = batch.getActorId();
          const uint64_t sequence = batch.getSequence();
          const std::string problem = wire::check_batch(batch, uint32_t(options_.obs_dim),
                                                        uint32_t(options_.action_dim), options_.max_insert_batch);
          if (!problem.empty()) {
            ++counters_.rejected;
            reply_error(identity, kind, "insert rejected: " + problem, actor, sequence);
            return;
          }
          auto [it, fresh] = last_sequence_.try_emplace(actor, 0);
          if (!fresh && sequence < it->second) {
            // Already received (a resend after a reconnect): acknowledge, store nothing.
            ++counters_.duplicates;
            capnp::MallocMessageBuilder reply;
            auto ack = reply.initRoot<proto::ReplayReply>().initInsertAck();
            ack.setActorId(actor);
            ack.setSequence(sequence);
            ack.setShardInserts(uint64_t(table_.inserts()));
            send(identity, reply);
            return;
          }
          it->second = sequence + 1;
          pending_inserts_.push_back({std::move(identity), std::move(message), now_seconds()});
          return;
        }
        case proto::ReplayRequest::SAMPLE: {
          kind = "sample";
          auto s = request.getSample();
          const uint32_t count = s.getBatchSize();
          if (count == 0 || count > options_.max_sample_batch) {
            ++counters_.rejected;
            reply_error(identity, kind,
                        "batchSize " + std::to_string(count) + " not allowed; allowed: 1 to " +
                            std::to_string(options_.max_sample_batch),
                        0, 0, s.getRequestId());
            return;
          }
          pending_samples_.push_back({std::move(identity), s.getRequestId(), count, now_seconds()});
          return;
        }
        case proto::ReplayRequest::STATS:
          kind = "stats";
          answer_stats(identity);
          return;
        default:
          ++counters_.rejected;
          reply_error(identity, kind, "unknown request kind; expected insert, sample or stats");
          return;
      }
    });
  } catch (const bus::BadMessage& e) {
    ++counters_.rejected;
    reply_error(identity, kind, e.what());
  }
}

void ShardServer::drain_pending() {
  bool progress = true;
  while (progress) {
    progress = false;
    while (!pending_inserts_.empty()) {
      auto& p = pending_inserts_.front();
      const auto count = bus::decode([&] { return p.message->root<proto::ReplayRequest>().getInsert().getCount(); });
      if (!limiter_.can_insert(count)) break;
      counters_.insert_blocked_s += now_seconds() - p.since;
      store(p.identity, *p.message);
      pending_inserts_.pop_front();
      progress = true;
    }
    while (!pending_samples_.empty()) {
      auto& p = pending_samples_.front();
      if (!limiter_.can_sample(p.count, table_.size())) break;
      counters_.sample_blocked_s += now_seconds() - p.since;
      answer_sample(p.identity, p.request_id, p.count);
      pending_samples_.pop_front();
      progress = true;
    }
  }
}

void ShardServer::store(const zmq::message_t& identity, bus::InboundMessage& message) {
  // Validated on arrival (check_batch), so the arrays have the right lengths.
  auto batch = message.root<proto::ReplayRequest>().getInsert();
  const auto obs = wire::floats(batch.getObservations());
  const auto next = wire::floats(batch.getNextObservations());
  const auto act = wire::floats(batch.getActions());
  const auto rew = wire::floats(batch.getRewards());
  const auto disc = wire::floats(batch.getDiscounts());
  const auto term = batch.getTerminated();
  const auto trunc = batch.getTruncated();
  const size_t od = size_t(options_.obs_dim), ad = size_t(options_.action_dim);
  const uint32_t n = batch.getCount();
  for (uint32_t i = 0; i < n; ++i) {
    table_.insert({obs.subspan(i * od, od), act.subspan(i * ad, ad), rew[i], disc[i],
                   next.subspan(i * od, od), term[i], trunc[i]});
  }
  limiter_.record_insert(n);
  ++counters_.insert_batches;

  capnp::MallocMessageBuilder reply;
  auto ack = reply.initRoot<proto::ReplayReply>().initInsertAck();
  ack.setActorId(batch.getActorId());
  ack.setSequence(batch.getSequence());
  ack.setShardInserts(uint64_t(table_.inserts()));
  send(identity, reply);
}

void ShardServer::answer_sample(const zmq::message_t& identity, uint64_t request_id, uint32_t count) {
  const size_t od = size_t(options_.obs_dim), ad = size_t(options_.action_dim);
  std::span<int64_t> slots(slots_.data(), count);
  table_.sample_uniform(rng_, slots);
  limiter_.record_sample(count);
  counters_.samples += count;
  ++counters_.sample_batches;

  capnp::MallocMessageBuilder reply(reply_scratch_.first_segment());
  auto s = reply.initRoot<proto::ReplayReply>().initSample();
  s.setRequestId(request_id);
  s.setShardInserts(uint64_t(table_.inserts()));
  s.setShardSize(uint64_t(table_.size()));
  auto b = s.initBatch();
  b.setCount(count);
  b.setObsDim(uint32_t(od));
  b.setActionDim(uint32_t(ad));
  auto obs = wire::floats(b.initObservations(uint32_t(count * od)));
  auto act = wire::floats(b.initActions(uint32_t(count * ad)));
  auto rew = wire::floats(b.initRewards(count));
  auto disc = wire::floats(b.initDiscounts(count));
  auto next = wire::floats(b.initNextObservations(uint32_t(count * od)));
  auto term = b.initTerminated(count);
  auto trunc = b.initTruncated(count);
  for (uint32_t i = 0; i < count; ++i) {
    const int64_t slot = slots[i];
    std::ranges::copy(table_.observation(slot), obs.begin() + i * od);
    std::ranges::copy(table_.next_observation(slot), next.begin() + i * od);
    std::ranges::copy(table_.action(slot), act.begin() + i * ad);
    rew[i] = table_.reward(slot);
    disc[i] = table_.discount(slot);
    term.set(i, table_.terminated(slot));
    trunc.set(i, table_.truncated(slot));
  }
  send(identity, reply);
}

void ShardServer::answer_stats(const zmq::message_t& identity) {
  capnp::MallocMessageBuilder reply;
  auto s = reply.initRoot<proto::ReplayReply>().initStats();
  s.setShardIndex(uint32_t(options_.index));
  s.setSize(uint64_t(table_.size()));
  s.setCapacity(uint64_t(table_.capacity()));
  s.setInserts(uint64_t(table_.inserts()));
  s.setSamples(counters_.samples);
  s.setInsertBatches(counters_.insert_batches);
  s.setSampleBatches(counters_.sample_batches);
  s.setRejected(counters_.rejected);
  s.setDuplicates(counters_.duplicates);
  s.setInsertBlockedSeconds(counters_.insert_blocked_s);
  s.setSampleBlockedSeconds(counters_.sample_blocked_s);
  s.setPendingInserts(uint32_t(pending_inserts_.size()));
  s.setPendingSamples(uint32_t(pending_samples_.size()));
  s.setUptimeSeconds(now_seconds() - started_);
  s.setMemoryBytes(uint64_t(table_.memory_bytes()));
  send(identity, reply);
}

void ShardServer::reply_error(const zmq::message_t& identity, const std::string& kind,
                              const std::string& reason, uint32_t actor, uint64_t sequence,
                              uint64_t request_id) {
  spdlog::warn("shard {}: rejected {} request: {}", options_.index, kind, reason);
  capnp::MallocMessageBuilder reply;
  auto e = reply.initRoot<proto::ReplayReply>().initError();
  e.setReason(reason);
  e.setRequestKind(kind);
  e.setActorId(actor);
  e.setSequence(sequence);
  e.setRequestId(request_id);
  send(identity, reply);
}

void ShardServer::send(const zmq::message_t& identity, capnp::MessageBuilder& reply) {
  zmq::message_t id(identity.data(), identity.size());
  // A peer that went away makes ROUTER drop the reply silently; nothing to do then.
  if (!socket_.send(id, zmq::send_flags::sndmore | zmq::send_flags::dontwait)) return;
  auto frame = bus::to_frame(reply);
  (void)socket_.send(frame, zmq::send_flags::dontwait);
}

}  // namespace polyak::replay
