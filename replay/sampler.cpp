#include "replay/sampler.h"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <limits>
#include <numeric>

#include <spdlog/spdlog.h>

#include "common/clock.h"
#include "common/wire.h"
#include "polyak/proto/replay.capnp.h"

namespace polyak::replay {

ReplaySampler::ReplaySampler(zmq::context_t& context, const SamplerOptions& o)
    : options_(o), rng_(o.seed), connections_(context, o.endpoints, o.security, "replay sampler"), incarnation_(o.endpoints.size(), 0), shard_inserts_(o.endpoints.size(), 0),
      shard_size_(o.endpoints.size(), 0), shard_mass_(o.endpoints.size(), 0),
      shard_credit_(o.endpoints.size(), std::numeric_limits<double>::quiet_NaN()),
      priority_scratch_(size_t(o.batch_size) * 16 + 1024), per_shard_(o.endpoints.size()),
      last_heard_(o.endpoints.size(), now_seconds()), last_ping_(o.endpoints.size(), 0), down_(o.endpoints.size(), 0) {
  if (o.batch_size < 1 || o.prefetch < 1) throw std::invalid_argument("replay sampler needs batch_size >= 1 and prefetch >= 1");
  const size_t shards = size_t(connections_.size());
  tickets_.resize(size_t(o.prefetch));
  for (auto& t : tickets_) {
    t = {std::vector<int>(shards), std::vector<double>(shards), std::vector<double>(shards),
         std::vector<uint64_t>(shards), std::vector<double>(shards, 0.0),
         std::vector<std::unique_ptr<bus::InboundMessage>>(shards)};
    request_batch(t);
  }
}

void ReplaySampler::request_batch(Ticket& t, bool charge) {
  const size_t shards = size_t(connections_.size());
  for (auto& reply : t.replies) reply.reset();
  // Shares over the shards that are up: their masses once every one has reported one,
  // equal before (a shard that never reported must still be asked, or it would never
  // report). A shard that is down gets no share and is not asked.
  double total = 0;
  bool known = true;
  size_t up = 0;
  for (size_t s = 0; s < shards; ++s) {
    if (down_[s]) continue;
    ++up;
    total += shard_mass_[s];
    known = known && shard_mass_[s] > 0;
  }
  for (size_t s = 0; s < shards; ++s) {
    t.shares[s] = down_[s] ? 0.0 : known ? shard_mass_[s] / total : 1.0 / double(up);
  }
  // Systematic split: points (offset + j) / B, j = 0..B-1, on the cumulative shares.
  const int b = options_.batch_size;
  const double offset = rng_.uniform();
  size_t last_up = 0;
  for (size_t s = 0; s < shards; ++s) last_up = down_[s] ? last_up : s;
  double upper = 0;
  int assigned = 0;
  for (size_t s = 0; s < shards; ++s) {
    upper += t.shares[s] * b;
    int through = std::min(b, int(std::ceil(upper - offset)));  // a shard down (share 0) gets none
    if (s == last_up) through = b;                              // the last one up takes what rounding left
    if (s > last_up) through = assigned;
    t.counts[s] = std::max(0, through - assigned);
    assigned += t.counts[s];
  }
  // Every shard that is up is asked, even for no draws: each is charged its share of the
  // batch's B samples, so that the limiters together see the learner's global pace however
  // this batch's draws fall.
  if (charge) charge_shares(t.costs, up);
  for (size_t s = 0; s < shards; ++s) {
    if (down_[s]) {
      t.counts[s] = 0;
      if (t.ids[s] == kRetrying) --retries_scheduled_;
      t.ids[s] = kNotAsked;
      continue;
    }
    t.costs[s] = charge ? std::max(t.costs[s] * b, 1e-9) : 1e-9;
    send_request(int(s), t);
  }
}

void ReplaySampler::charge_shares(std::vector<double>& costs, size_t up) const {
  const size_t shards = costs.size();
  double credit = 0, inserts = 0;
  bool credits_known = true;
  for (size_t s = 0; s < shards; ++s) {
    if (down_[s]) continue;
    credits_known = credits_known && std::isfinite(shard_credit_[s]);
    credit += std::isfinite(shard_credit_[s]) ? std::max(shard_credit_[s], 0.0) : 0.0;
    inserts += double(shard_inserts_[s]);
  }
  for (size_t s = 0; s < shards; ++s) {
    if (down_[s]) {
      costs[s] = 0;
    } else if (credits_known && credit > 0) {
      costs[s] = std::max(shard_credit_[s], 0.0) / credit;
    } else {
      costs[s] = inserts > 0 ? double(shard_inserts_[s]) / inserts : 1.0 / double(up);
    }
  }
}

void ReplaySampler::watch_shards() {
  if (options_.shard_timeout_s <= 0) return;
  const double now = now_seconds();
  const size_t shards = size_t(connections_.size());
  for (size_t s = 0; s < shards; ++s) {
    // A shard whose samples wait on its rate limiter is quiet but up: its counters come at once.
    if (now - last_heard_[s] > options_.shard_timeout_s / 4 && now - last_ping_[s] > options_.shard_timeout_s / 4) {
      capnp::MallocMessageBuilder message(64);
      message.initRoot<proto::ReplayRequest>().setStats();
      auto frame = bus::to_frame(message);
      (void)connections_.send(int(s), frame);
      last_ping_[s] = now;
    }
    if (down_[s] || now - last_heard_[s] <= options_.shard_timeout_s) continue;
    const auto others_up = std::count(down_.begin(), down_.end(), 0) - 1;
    if (others_up == 0) continue;  // the last shard up: wait for it
    down_[s] = 1;
    ++down_events_;
    spdlog::warn("replay shard {} silent for {:.1f} s: sampling from the other {} until it answers again", s,
                 now - last_heard_[s], others_up);
    // The batches that wait on it are split again over the shards that are up (the parts
    // already answered are dropped: a new split needs new draws).
    for (auto& t : tickets_) {
      if (t.ids[s] != kNotAsked && !t.replies[s]) request_batch(t, /*charge=*/false);
    }
  }
}

void ReplaySampler::send_request(int shard, Ticket& t) {
  capnp::MallocMessageBuilder message(request_scratch_.first_segment());
  auto r = message.initRoot<proto::ReplayRequest>().initSample();
  if (t.ids[size_t(shard)] == kRetrying) --retries_scheduled_;
  t.ids[size_t(shard)] = next_request_id_++;
  r.setRequestId(t.ids[size_t(shard)]);
  r.setBatchSize(uint32_t(t.counts[size_t(shard)]));
  r.setLimiterCost(t.costs[size_t(shard)]);
  auto frame = bus::to_frame(message);
  if (!connections_.send(shard, frame)) {
    throw std::runtime_error("cannot queue a sample request to replay shard " + std::to_string(shard));
  }
}

void ReplaySampler::schedule_retry(size_t k, int shard) {
  Ticket& t = tickets_[k];
  if (t.ids[size_t(shard)] != kRetrying) ++retries_scheduled_;
  t.ids[size_t(shard)] = kRetrying;  // a late answer to the old id is dropped
  t.retry_at[size_t(shard)] = now_seconds() + kRetryAfterS;
}

void ReplaySampler::send_due_retries() {
  if (retries_scheduled_ == 0) return;
  const double now = now_seconds();
  for (size_t k = 0; k < tickets_.size(); ++k) {  // oldest first
    Ticket& t = tickets_[(oldest_ + k) % tickets_.size()];
    for (size_t s = 0; s < t.ids.size(); ++s) {
      if (t.ids[s] != kRetrying || t.retry_at[s] > now) continue;
      send_request(int(s), t);  // same draws and cost: the shard charged nothing for it
      ++retried_;
    }
  }
}

void ReplaySampler::reissue(int shard) {
  for (size_t k = 0; k < tickets_.size(); ++k) {  // oldest first
    Ticket& t = tickets_[(oldest_ + k) % tickets_.size()];
    if (t.replies[size_t(shard)] || t.ids[size_t(shard)] == kNotAsked) continue;
    send_request(shard, t);  // a new id: a late answer to the old one is dropped
    ++reissued_;
  }
}

void ReplaySampler::receive(int shard) {
  for (zmq::message_t frame; connections_.receive(shard, frame);) {
    (void)handle_reply(shard, std::move(frame));
  }
}

std::optional<size_t> ReplaySampler::waiting_ticket(int shard, uint64_t request_id) const {
  for (size_t k = 0; k < tickets_.size(); ++k) {
    if (request_id < kRetrying && tickets_[k].ids[size_t(shard)] == request_id && !tickets_[k].replies[size_t(shard)]) return k;
  }
  return std::nullopt;
}

ReplyOutcome ReplaySampler::handle_reply(int shard, zmq::message_t frame) {
  std::optional<size_t> named;
  try {
    auto message = std::make_unique<bus::InboundMessage>(std::move(frame));
    bus::decode([&] { apply_reply(shard, message, named); });
    last_heard_[size_t(shard)] = now_seconds();
    if (down_[size_t(shard)]) {
      down_[size_t(shard)] = 0;
      spdlog::info("replay shard {} answers again: sampling from it again", shard);
    }
    return ReplyOutcome::taken();
  } catch (const bus::BadMessage& e) {
    ++rejected_replies_;
    if (dropped_warnings_.admit()) {
      spdlog::warn("replay shard {}: dropped a reply ({} so far): {}{}", shard, rejected_replies_, e.what(),
                   named ? "; asking again" : "");
    }
    if (named) {
      send_request(shard, tickets_[*named]);  // a new id: should the old one be answered after all, that is dropped
      ++reissued_;
    }
    return ReplyOutcome::dropped(e.what());
  }
}

namespace {

// What is wrong with the counters a shard reports with stats and samples, or "".
std::string counters_problem(uint64_t inserts, uint64_t size, double mass) {
  // No run comes near 2^53 inserts; below it the sums over shards cannot overflow.
  if (inserts > (uint64_t(1) << 53)) return "inserts " + std::to_string(inserts) + " above 2^53";
  if (size > inserts) return "size " + std::to_string(size) + " above its inserts " + std::to_string(inserts);
  if (!std::isfinite(mass) || mass < 0) return "mass " + std::to_string(mass) + " is not finite and >= 0";
  return "";
}

// The most frames a sample reply carries: two stacks a transition.
uint64_t max_reply_frames(const SamplerOptions& o) {
  return o.frame_bytes == 0 ? 0 : 2 * uint64_t(o.batch_size) * uint64_t(o.obs_dim / o.frame_bytes);
}

// Writes the frame stacks of an image batch's n transitions into columns (obs_dim x n,
// column-major), as floats 0..255.
void unpack_frames(proto::TransitionBatch::Reader b, capnp::List<uint32_t>::Reader which, int frame_bytes, float* columns) {
  const auto frames = b.getFrames();
  const auto index = wire::indices(which);
  for (size_t k = 0; k < index.size(); ++k) {
    const uint8_t* frame = frames.begin() + size_t(index[k]) * size_t(frame_bytes);
    float* out = columns + k * size_t(frame_bytes);
    for (int p = 0; p < frame_bytes; ++p) out[p] = float(frame[p]);
  }
}

// What is wrong with a sample reply of `asked` draws (its count already checked), or "".
std::string sample_reply_problem(proto::SampleReply::Reader r, uint32_t asked, const SamplerOptions& options) {
  // A request for no draws (the shard only got charged) is answered with an empty batch.
  std::string problem = asked == 0 ? std::string()
                                   : wire::check_batch(r.getBatch(), uint32_t(options.obs_dim), uint32_t(options.action_dim),
                                                       uint32_t(options.batch_size),
                                                       {uint32_t(options.frame_bytes), max_reply_frames(options)});
  if (problem.empty() && (r.getKeys().size() != asked || r.getProbabilities().size() != asked)) {
    problem = std::to_string(r.getKeys().size()) + " keys and " + std::to_string(r.getProbabilities().size()) +
              " probabilities for " + std::to_string(asked) + " transitions";
  }
  if (problem.empty()) {
    const auto probabilities = r.getProbabilities();
    for (uint32_t i = 0; i < asked; ++i) {
      const double p = probabilities[i];
      if (!(p > 0 && p <= 1)) {
        problem = "probability " + std::to_string(i) + " is " + std::to_string(p) + ", outside (0, 1]";
        break;
      }
    }
  }
  if (problem.empty()) problem = counters_problem(r.getShardInserts(), r.getShardSize(), r.getShardMass());
  if (problem.empty() && std::isnan(r.getSampleCredit())) problem = "sampleCredit NaN";
  if (problem.empty() && asked > 0 && !(r.getShardSize() > 0 && r.getShardMass() > 0)) {
    problem = "drew " + std::to_string(asked) + " transitions from a shard of size " +
              std::to_string(r.getShardSize()) + " and mass " + std::to_string(r.getShardMass());
  }
  if (problem.empty() && r.getShardSize() > 0 && !(r.getMinWeight() > 0 && r.getMinWeight() <= r.getShardMass())) {
    problem = "minWeight " + std::to_string(r.getMinWeight()) + " outside (0, shardMass " +
              std::to_string(r.getShardMass()) + "]";
  }
  if (problem.empty()) {  // no drawn item is less likely than the least likely one
    const auto probabilities = r.getProbabilities();
    for (uint32_t i = 0; i < asked; ++i) {
      if (probabilities[i] * r.getShardMass() < r.getMinWeight() * (1 - 1e-9)) {
        problem = "probability " + std::to_string(i) + " is below minWeight / shardMass";
        break;
      }
    }
  }
  return problem;
}

}  // namespace

void ReplaySampler::apply_error(int shard, proto::ErrorReply::Reader e) {
  const std::string from_shard = "replay shard " + std::to_string(shard);
  const std::string kind = e.getRequestKind().cStr(), reason = e.getReason().cStr();
  const auto waiting = kind == "sample" ? waiting_ticket(shard, e.getRequestId()) : std::nullopt;
  if (waiting && e.getRetryable()) {
    if (retry_warnings_.admit()) {
      spdlog::warn("{} could not keep a sample request ({}); asking again{}", from_shard, reason,
                   retry_warnings_.unmentioned());
    }
    schedule_retry(*waiting, shard);
    return;
  }
  if (waiting || kind == "priorities") throw std::runtime_error(from_shard + " refused a " + kind + " request: " + reason);
  throw bus::BadMessage("error reply about no request waiting (" + kind + " request, id " +
                        std::to_string(e.getRequestId()) + "): " + reason);
}

void ReplaySampler::apply_reply(int shard, std::unique_ptr<bus::InboundMessage>& message, std::optional<size_t>& named) {
  const size_t s = size_t(shard);
  auto reply = message->root<proto::ReplayReply>();
  uint64_t incarnation = 0;
  switch (reply.which()) {
    case proto::ReplayReply::ERROR:
      apply_error(shard, reply.getError());
      return;  // no incarnation in it
    case proto::ReplayReply::STATS: {
      auto stats = reply.getStats();
      const uint64_t inserts = stats.getInserts(), size = stats.getSize();
      const double mass = stats.getMass();
      std::string problem = counters_problem(inserts, size, mass);
      if (problem.empty() && size > stats.getCapacity()) problem = "size " + std::to_string(size) + " above its capacity";
      if (!problem.empty()) throw bus::BadMessage("stats: " + problem);
      if (std::isnan(stats.getSampleCredit())) throw bus::BadMessage("stats: sampleCredit NaN");
      shard_inserts_[s] = inserts;
      shard_size_[s] = size;
      shard_mass_[s] = mass;
      shard_credit_[s] = stats.getSampleCredit();
      incarnation = stats.getIncarnation();
      break;
    }
    case proto::ReplayReply::PRIORITY_ACK: {
      auto ack = reply.getPriorityAck();
      // An update carries at most a batch's keys.
      if (uint64_t(ack.getUpdated()) + ack.getStale() > uint64_t(options_.batch_size)) {
        throw bus::BadMessage("priority acknowledgement of " + std::to_string(uint64_t(ack.getUpdated()) + ack.getStale()) +
                              " keys; an update carries at most " + std::to_string(options_.batch_size));
      }
      stale_updates_ += ack.getStale();
      return;  // no incarnation in it
    }
    case proto::ReplayReply::SAMPLE: {
      auto r = reply.getSample();
      const uint64_t id = r.getRequestId();
      named = waiting_ticket(shard, id);
      if (!named) {
        if (id >= next_request_id_) throw bus::BadMessage("sample reply to request id " + std::to_string(id) + ", never sent");
        return;  // the answer to a request asked again since (its shard restarted): dropped
      }
      const auto b = r.getBatch();
      const uint32_t asked = uint32_t(tickets_[*named].counts[s]);
      const std::string of_request = "sample reply to request " + std::to_string(id) + ": ";
      if (b.getCount() != asked) {
        throw bus::BadMessage(of_request + std::to_string(b.getCount()) + " transitions; " + std::to_string(asked) +
                              " were asked");
      }
      const std::string problem = sample_reply_problem(r, asked, options_);
      if (!problem.empty()) throw bus::BadMessage(of_request + problem);
      shard_inserts_[s] = r.getShardInserts();
      shard_size_[s] = r.getShardSize();
      shard_mass_[s] = r.getShardMass();
      shard_credit_[s] = r.getSampleCredit();
      incarnation = r.getIncarnation();
      tickets_[*named].replies[s] = std::move(message);
      break;
    }
    default:
      throw bus::BadMessage("unexpected reply kind " + std::to_string(unsigned(reply.which())) +
                            "; samples get sample, stats, priorityAck or error");
  }
  if (incarnation != 0 && incarnation != incarnation_[s]) {
    const bool restarted = incarnation_[s] != 0;
    incarnation_[s] = incarnation;
    if (restarted) reissue(shard);  // every part still waiting (not the one just answered)
  }
}

bool ReplaySampler::next(Batch& out, int timeout_ms) {
  const double start = now_seconds();
  const double deadline = start + timeout_ms * 1e-3;
  for (;;) {
    bool complete = true;
    for (size_t shard = 0; shard < size_t(connections_.size()); ++shard) receive(int(shard));
    watch_shards();
    send_due_retries();
    for (size_t shard = 0; shard < size_t(connections_.size()); ++shard) {
      const Ticket& t = tickets_[oldest_];
      complete = complete && (t.replies[shard] != nullptr || t.ids[shard] == kNotAsked);
    }
    if (complete) break;
    const double left = deadline - now_seconds();
    if (left <= 0) {
      waited_s_ += now_seconds() - start;
      return false;
    }
    // Woken at least every 50 ms while a timeout is set, to notice a silent shard.
    // And while a part waits to be asked again.
    const double wake = options_.shard_timeout_s > 0 || retries_scheduled_ > 0 ? std::min(left, kRetryAfterS) : left;
    connections_.poll(int(wake * 1e3) + 1);
  }
  waited_s_ += now_seconds() - start;

  const int od = options_.obs_dim, ad = options_.action_dim;
  int column = 0;
  out.replay_size = replay_size();
  out.min_probability = 0;
  Ticket& ticket = tickets_[oldest_];
  for (size_t shard = 0; shard < size_t(connections_.size()); ++shard) {
    if (!ticket.replies[shard]) continue;  // not asked: it was down
    auto s = ticket.replies[shard]->root<proto::ReplayReply>().getSample();
    if (s.getShardSize() > 0 && ticket.shares[shard] > 0) {
      // Its least likely item, as a draw of this batch would pick it: share_s * w_min / mass_s.
      const double least = ticket.shares[shard] * s.getMinWeight() / s.getShardMass();
      if (out.min_probability == 0 || least < out.min_probability) out.min_probability = least;
    }
    auto b = s.getBatch();
    const int n = int(b.getCount());
    // A shard may serve none of a batch's draws; then `column` may already be one past the
    // last column, which col() must not be asked for.
    if (n == 0) continue;
    // Transition-major arrays are exactly column-major (dim x n) matrices; a stack's frames
    // lie one after another in its column.
    if (options_.frame_bytes > 0) {
      unpack_frames(b, b.getObservationFrames(), options_.frame_bytes, out.obs.col(column).data());
      unpack_frames(b, b.getNextObservationFrames(), options_.frame_bytes, out.next_obs.col(column).data());
    } else {
      std::memcpy(out.obs.col(column).data(), wire::floats(b.getObservations()).data(), sizeof(float) * n * od);
      std::memcpy(out.next_obs.col(column).data(), wire::floats(b.getNextObservations()).data(), sizeof(float) * n * od);
    }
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
  out.obs_dtype = options_.frame_bytes > 0 ? Dtype::kUint8 : Dtype::kFloat32;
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
  for (size_t shard = 0; shard < size_t(connections_.size()); ++shard) {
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
    (void)connections_.send(int(shard), frame);  // a full queue drops it: priorities are advisory
  }
}

void ReplaySampler::request_stats() {
  for (int shard = 0; shard < connections_.size(); ++shard) {
    capnp::MallocMessageBuilder message(64);
    message.initRoot<proto::ReplayRequest>().setStats();
    auto frame = bus::to_frame(message);
    (void)connections_.send(shard, frame);
  }
}

uint64_t ReplaySampler::env_steps() const {
  return std::accumulate(shard_inserts_.begin(), shard_inserts_.end(), uint64_t{0});
}
uint64_t ReplaySampler::replay_size() const {
  return std::accumulate(shard_size_.begin(), shard_size_.end(), uint64_t{0});
}

}  // namespace polyak::replay
