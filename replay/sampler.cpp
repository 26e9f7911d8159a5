#include "replay/sampler.h"

#include <cmath>
#include <cstring>
#include <numeric>

#include "common/clock.h"
#include "common/wire.h"
#include "polyak/proto/replay.capnp.h"

namespace polyak::replay {

void set_importance_weights(Batch& batch, double beta) {
  const double n = double(batch.replay_size);
  const int b = int(batch.weights.size());
  double largest = 0;
  for (int i = 0; i < b; ++i) {
    const double w = std::pow(n * batch.probabilities[size_t(i)], -beta);
    batch.weights[i] = float(w);
    largest = std::max(largest, w);
  }
  if (largest > 0) batch.weights /= float(largest);
}

ReplaySampler::ReplaySampler(zmq::context_t& context, const SamplerOptions& o)
    : options_(o), rng_(o.seed), incarnation_(o.endpoints.size(), 0), shard_inserts_(o.endpoints.size(), 0),
      shard_size_(o.endpoints.size(), 0), shard_mass_(o.endpoints.size(), 0),
      priority_scratch_(size_t(o.batch_size) * 16 + 1024), per_shard_(o.endpoints.size()) {
  if (o.endpoints.empty()) throw std::invalid_argument("replay sampler needs at least one shard endpoint");
  if (o.batch_size < 1 || o.prefetch < 1) throw std::invalid_argument("replay sampler needs batch_size >= 1 and prefetch >= 1");
  for (const auto& endpoint : o.endpoints) {
    auto& s = sockets_.emplace_back(context, zmq::socket_type::dealer);
    bus::configure_socket(s, 1000, 1000);
    bus::connect(s, endpoint, o.security);
  }
  for (auto& s : sockets_) poll_items_.push_back({s.handle(), 0, ZMQ_POLLIN, 0});
  const size_t shards = sockets_.size();
  tickets_.resize(size_t(o.prefetch));
  for (auto& t : tickets_) {
    t = {std::vector<int>(shards), std::vector<double>(shards), std::vector<double>(shards),
         std::vector<uint64_t>(shards), std::vector<std::unique_ptr<bus::InboundMessage>>(shards)};
    request_batch(t);
  }
}

void ReplaySampler::request_batch(Ticket& t) {
  const size_t shards = sockets_.size();
  for (auto& reply : t.replies) reply.reset();
  // Shares: the shards' masses once every shard has reported one, equal before (a shard
  // that never reported must still be asked, or it would never report).
  const double total = std::accumulate(shard_mass_.begin(), shard_mass_.end(), 0.0);
  const bool known = std::ranges::all_of(shard_mass_, [](double m) { return m > 0; });
  for (size_t s = 0; s < shards; ++s) t.shares[s] = known ? shard_mass_[s] / total : 1.0 / double(shards);
  // Systematic split: points (offset + j) / B, j = 0..B-1, on the cumulative shares.
  const int b = options_.batch_size;
  const double offset = rng_.uniform();
  double upper = 0;
  int assigned = 0;
  for (size_t s = 0; s < shards; ++s) {
    upper += t.shares[s] * b;
    const int through = s + 1 == shards ? b : std::min(b, int(std::ceil(upper - offset)));
    t.counts[s] = std::max(0, through - assigned);
    assigned += t.counts[s];
  }
  // Every shard is asked, even for no draws: each is charged its share of the inserts, so
  // that every shard's rate limiter sees the learner's global pace (B samples per batch
  // against all inserts) however this batch's draws fall.
  const double inserts = double(env_steps());
  for (size_t s = 0; s < shards; ++s) {
    const double share = inserts > 0 ? double(shard_inserts_[s]) / inserts : 1.0 / double(shards);
    t.costs[s] = std::max(share * b, 1e-9);
    send_request(int(s), t);
  }
}

void ReplaySampler::send_request(int shard, Ticket& t) {
  capnp::MallocMessageBuilder message(request_scratch_.first_segment());
  auto r = message.initRoot<proto::ReplayRequest>().initSample();
  t.ids[size_t(shard)] = next_request_id_++;
  r.setRequestId(t.ids[size_t(shard)]);
  r.setBatchSize(uint32_t(t.counts[size_t(shard)]));
  r.setLimiterCost(t.costs[size_t(shard)]);
  auto frame = bus::to_frame(message);
  if (!sockets_[size_t(shard)].send(frame, zmq::send_flags::dontwait)) {
    throw std::runtime_error("cannot queue a sample request to replay shard " + std::to_string(shard));
  }
}

void ReplaySampler::reissue(int shard) {
  for (size_t k = 0; k < tickets_.size(); ++k) {  // oldest first
    Ticket& t = tickets_[(oldest_ + k) % tickets_.size()];
    if (t.replies[size_t(shard)]) continue;
    send_request(shard, t);  // a new id: a late answer to the old one is dropped
    ++reissued_;
  }
}

void ReplaySampler::receive(int shard) {
  zmq::message_t frame;
  while (sockets_[shard].recv(frame, zmq::recv_flags::dontwait)) {
    auto message = std::make_unique<bus::InboundMessage>(std::move(frame));
    uint64_t request_id = 0;
    const bool is_sample = bus::decode([&] {
      auto reply = message->root<proto::ReplayReply>();
      if (reply.isError()) {
        throw std::runtime_error("replay shard " + std::to_string(shard) + " refused a " +
                                 reply.getError().getRequestKind().cStr() + " request: " +
                                 reply.getError().getReason().cStr());
      }
      uint64_t incarnation = 0;
      if (reply.isStats()) {
        shard_inserts_[shard] = reply.getStats().getInserts();
        shard_size_[shard] = reply.getStats().getSize();
        shard_mass_[shard] = reply.getStats().getMass();
        incarnation = reply.getStats().getIncarnation();
      } else if (reply.isSample()) {
        incarnation = reply.getSample().getIncarnation();
      }
      if (incarnation != 0 && incarnation != incarnation_[size_t(shard)]) {
        const bool restarted = incarnation_[size_t(shard)] != 0;
        incarnation_[size_t(shard)] = incarnation;
        if (restarted) reissue(shard);
      }
      if (reply.isStats()) return false;
      if (reply.isPriorityAck()) {
        stale_updates_ += reply.getPriorityAck().getStale();
        return false;
      }
      if (!reply.isSample()) throw bus::BadMessage("expected a sample reply");
      auto s = reply.getSample();
      const auto b = s.getBatch();
      // A request for no draws (the shard only got charged) is answered with an empty batch.
      const std::string problem = b.getCount() == 0 ? std::string()
                                                    : wire::check_batch(b, uint32_t(options_.obs_dim),
                                                                        uint32_t(options_.action_dim),
                                                                        uint32_t(options_.batch_size));
      if (!problem.empty()) throw bus::BadMessage("sample reply from shard " + std::to_string(shard) + ": " + problem);
      if (s.getKeys().size() != b.getCount() || s.getProbabilities().size() != b.getCount()) {
        throw bus::BadMessage("sample reply from shard " + std::to_string(shard) + " lacks keys or probabilities");
      }
      for (double p : s.getProbabilities()) {
        if (!(p > 0 && p <= 1)) throw bus::BadMessage("sample reply from shard " + std::to_string(shard) + " has a probability outside (0, 1]");
      }
      shard_inserts_[shard] = s.getShardInserts();
      shard_size_[shard] = s.getShardSize();
      shard_mass_[shard] = s.getShardMass();
      request_id = s.getRequestId();
      return true;
    });
    if (!is_sample) continue;
    for (auto& t : tickets_) {
      if (t.ids[size_t(shard)] != request_id || t.replies[size_t(shard)]) continue;
      if (uint32_t(t.counts[size_t(shard)]) != message->root<proto::ReplayReply>().getSample().getBatch().getCount()) {
        throw bus::BadMessage("sample reply from shard " + std::to_string(shard) + " has " +
                              std::to_string(message->root<proto::ReplayReply>().getSample().getBatch().getCount()) +
                              " transitions; " + std::to_string(t.counts[size_t(shard)]) + " were asked");
      }
      t.replies[size_t(shard)] = std::move(message);
      break;
    }
    // No ticket: the answer to a request reissued since (its shard restarted). Dropped.
  }
}

bool ReplaySampler::next(Batch& out, int timeout_ms) {
  const double start = now_seconds();
  const double deadline = start + timeout_ms * 1e-3;
  for (;;) {
    bool complete = true;
    for (size_t shard = 0; shard < sockets_.size(); ++shard) {
      receive(int(shard));
      complete = complete && tickets_[oldest_].replies[shard] != nullptr;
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
  out.replay_size = replay_size();
  Ticket& ticket = tickets_[oldest_];
  for (size_t shard = 0; shard < sockets_.size(); ++shard) {
    auto s = ticket.replies[shard]->root<proto::ReplayReply>().getSample();
    auto b = s.getBatch();
    const int n = int(b.getCount());
    // Transition-major arrays are exactly column-major (dim x n) matrices.
    std::memcpy(out.obs.col(column).data(), wire::floats(b.getObservations()).data(), sizeof(float) * n * od);
    std::memcpy(out.next_obs.col(column).data(), wire::floats(b.getNextObservations()).data(), sizeof(float) * n * od);
    std::memcpy(out.actions.col(column).data(), wire::floats(b.getActions()).data(), sizeof(float) * n * ad);
    std::memcpy(out.rewards.data() + column, wire::floats(b.getRewards()).data(), sizeof(float) * n);
    std::memcpy(out.discounts.data() + column, wire::floats(b.getDiscounts()).data(), sizeof(float) * n);
    const auto keys = s.getKeys();
    const auto probabilities = s.getProbabilities();
    for (int i = 0; i < n; ++i) {
      out.keys[size_t(column + i)] = keys[uint32_t(i)];
      out.shards[size_t(column + i)] = int(shard);
      out.probabilities[size_t(column + i)] = ticket.shares[shard] * probabilities[uint32_t(i)];
    }
    column += n;
  }
  out.weights.setOnes();
  request_batch(ticket);  // the slot becomes the newest batch in flight
  oldest_ = (oldest_ + 1) % tickets_.size();
  return true;
}

void ReplaySampler::update_priorities(const Batch& batch, std::span<const double> priorities) {
  if (priorities.size() != batch.keys.size()) {
    throw std::invalid_argument("update_priorities: " + std::to_string(priorities.size()) + " priorities for a batch of " +
                                std::to_string(batch.keys.size()));
  }
  for (size_t i = 0; i < priorities.size(); ++i) {
    if (!std::isfinite(priorities[i]) || priorities[i] < 0) {
      throw std::invalid_argument("priority of batch column " + std::to_string(i) + " is " +
                                  std::to_string(priorities[i]) + "; priorities must be finite and >= 0 (did the critic diverge?)");
    }
  }
  std::ranges::fill(per_shard_, 0u);
  for (int s : batch.shards) ++per_shard_[size_t(s)];
  for (size_t shard = 0; shard < sockets_.size(); ++shard) {
    if (per_shard_[shard] == 0) continue;
    capnp::MallocMessageBuilder message(priority_scratch_.first_segment());
    auto u = message.initRoot<proto::ReplayRequest>().initUpdatePriorities();
    auto keys = u.initKeys(per_shard_[shard]);
    auto values = u.initPriorities(per_shard_[shard]);
    uint32_t j = 0;
    for (size_t i = 0; i < priorities.size(); ++i) {
      if (batch.shards[i] != int(shard)) continue;
      keys.set(j, batch.keys[i]);
      values.set(j, priorities[i]);
      ++j;
    }
    auto frame = bus::to_frame(message);
    (void)sockets_[shard].send(frame, zmq::send_flags::dontwait);  // a full queue drops it: priorities are advisory
  }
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
