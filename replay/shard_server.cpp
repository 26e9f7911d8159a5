#include "replay/shard_server.h"

#include "common/security.h"

#include <spdlog/spdlog.h>

#include <cmath>
#include <string_view>
#include <random>
#include <unistd.h>

#include "common/clock.h"
#include "common/wire.h"

namespace polyak::replay {

namespace {

// Largest request frame a shard accepts: a full insert batch or a full priority update,
// with room for Cap'n Proto's pointers and headers.
int64_t max_request_bytes(const ShardOptions& o) {
  // Image observations: up to two stacks of frames a transition, and their indices.
  const int64_t observations = o.frames.images() ? 2 * int64_t(o.frames.stack) * (o.frames.frame_bytes + 4) : 8 * int64_t(o.obs_dim);
  const int64_t insert = int64_t(o.max_insert_batch) * (observations + (o.action_dim + 4) * 4);
  const int64_t priorities = int64_t(o.max_sample_batch) * 16;
  return std::max(insert, priorities) + (64 << 10);
}

// The most frame bytes one insert message may carry: two unshared stacks a transition, and
// no more than the table keeps.
size_t max_message_frame_bytes(const ShardOptions& o) {
  const auto frames = std::min<int64_t>(o.frames.frame_capacity, 2 * int64_t(o.frames.stack) * o.max_insert_batch);
  return size_t(frames) * size_t(o.frames.frame_bytes);
}

// The first segment of a sample reply: room for a whole batch of float transitions; for
// images, for up to 256 transitions (two stacks of frames each), beyond which a reply grows.
size_t reply_scratch_bytes(const ShardOptions& o) {
  const size_t rest = size_t(o.action_dim + 4 + 16) * 4;
  if (!o.frames.images()) return size_t(o.max_sample_batch) * (2 * size_t(o.obs_dim) * 4 + rest) + 4096;
  const size_t frames = 2 * size_t(o.frames.stack) * (size_t(o.frames.frame_bytes) + 4);
  return std::min<size_t>(o.max_sample_batch, 256) * (frames + rest) + 4096;
}

}  // namespace

ShardServer::ShardServer(zmq::context_t& context, const ShardOptions& o)
    : options_(o),
      socket_(context, zmq::socket_type::router),
      table_(o.capacity, o.obs_dim, o.action_dim, make_selector(o.selector, o.capacity, o.priority_exponent), o.frames),
      admission_(RateLimiter(o.samples_per_insert, o.min_size, o.error_buffer, o.rate_limit), o.max_pending_inserts,
                 o.sample_bounds),
      rng_(o.seed),
      slots_(o.max_sample_batch),
      probabilities_(o.max_sample_batch),
      frame_ids_(o.frames.images() ? size_t(o.max_sample_batch) * 2 * size_t(o.frames.stack) : 0),
      decompressor_(o.frames.images() ? std::make_unique<FrameDecompressor>(max_message_frame_bytes(o)) : nullptr),
      reply_scratch_(reply_scratch_bytes(o)),
      started_(now_seconds()),
      incarnation_(std::random_device{}() ^ (uint64_t(std::random_device{}()) << 32) ^ uint64_t(getpid())) {
  if (auto problem = RateLimiter::check(o.samples_per_insert, o.min_size, o.error_buffer, o.rate_limit,
                                        {int64_t(o.max_insert_batch), double(o.max_sample_batch)})) {
    // Not refused: a client may well send smaller requests than the limits allow (the
    // config's validation refuses a run whose actual sizes deadlock).
    spdlog::warn("shard {}: requests of the largest sizes allowed could deadlock: {}", o.index, *problem);
  }
  if (!o.data_dir.empty()) {
    durability_ = std::make_unique<ShardDurability>(
        DurabilityOptions{o.data_dir, o.sync, o.snapshot_every_s, o.selector, o.index, o.accept_loss}, table_, admission_.limiter(),
        streams_,
        ShardDurability::Redo{[this](proto::TransitionBatch::Reader batch) { store(batch); },
                              [this](proto::PriorityUpdate::Reader update) { apply_priorities(update); }});
    counters_.recovered_items = uint64_t(table_.size());
  }
  bus::configure_socket(socket_, 10000, 10000);
  socket_.set(zmq::sockopt::maxmsgsize, max_request_bytes(o));
  endpoint_ = bus::bind(socket_, o.endpoint, o.security);
}

void ShardServer::run(const std::atomic<bool>& stop, const StatsCallback& every_second) {
  zmq::pollitem_t item{socket_.handle(), 0, ZMQ_POLLIN, 0};
  double last_stats = now_seconds();
  while (!stop.load()) {
    if (every_second && now_seconds() - last_stats >= 1.0) {
      capnp::MallocMessageBuilder message;
      auto s = message.initRoot<proto::ReplayStats>();
      fill_stats(s);
      every_second(s.asReader());
      last_stats = now_seconds();
    }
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
    expire_samples();
    drain_pending();
    commit_and_acknowledge();
    maybe_snapshot(false);
  }
  commit_and_acknowledge();
  maybe_snapshot(true);
}

void ShardServer::serve_one(zmq::message_t identity, zmq::message_t frame) {
  handle(std::move(identity), std::move(frame));
  drain_pending();
  commit_and_acknowledge();
}

namespace {

// The ZAP User-Id of the connection `frame` came on: CURVE's client key, the run's PLAIN
// user, or "" (no authentication). Valid while the frame (or what it moved into) lives.
std::string_view client_of(zmq::message_t& frame) {
  const char* user = zmq_msg_gets(frame.handle(), "User-Id");
  return user == nullptr ? std::string_view() : std::string_view(user);
}

}  // namespace

void ShardServer::handle(zmq::message_t identity, zmq::message_t frame) {
  const std::string_view client = client_of(frame);
  std::unique_ptr<bus::InboundMessage> message;
  std::string kind = "unknown";
  try {
    message = std::make_unique<bus::InboundMessage>(std::move(frame));
    bus::decode([&] {
      auto request = message->root<proto::ReplayRequest>();
      switch (request.which()) {
        case proto::ReplayRequest::INSERT:
          kind = "insert";
          handle_insert(identity, client, message, request.getInsert());
          return;
        case proto::ReplayRequest::SAMPLE:
          kind = "sample";
          handle_sample(identity, request.getSample());
          return;
        case proto::ReplayRequest::STATS:
          kind = "stats";
          answer_stats(identity);
          return;
        case proto::ReplayRequest::HELLO:
          kind = "hello";
          handle_hello(identity, client, *message, request.getHello());
          return;
        case proto::ReplayRequest::UPDATE_PRIORITIES:
          kind = "priorities";
          handle_priorities(identity, *message, request.getUpdatePriorities());
          return;
        default:
          ++counters_.rejected;
          reply_error(identity, kind, "unknown request kind; expected insert, sample, stats or updatePriorities");
          return;
      }
    });
  } catch (const bus::BadMessage& e) {
    ++counters_.rejected;
    reply_error(identity, kind, e.what());
  } catch (const std::invalid_argument& e) {
    // A value the table or selector refuses (e.g. a priority whose weight would overflow
    // the sum tree): the request fails, the shard keeps serving.
    ++counters_.rejected;
    reply_error(identity, kind, e.what());
  }
}

void ShardServer::handle_sample(zmq::message_t& identity, proto::SampleRequest::Reader s) {
  const uint32_t count = s.getBatchSize();
  const double cost = s.getLimiterCost() == 0 ? double(count) : s.getLimiterCost();
  std::string problem;
  if (count > options_.max_sample_batch) {
    problem = "batchSize " + std::to_string(count) + " not allowed; allowed: 1 to " +
              std::to_string(options_.max_sample_batch) + " (0 with a limiterCost)";
  } else if (!std::isfinite(cost) || cost < 0 || cost > double(options_.max_sample_batch)) {
    problem = "limiterCost " + std::to_string(s.getLimiterCost()) + " not allowed; allowed: 0 to " +
              std::to_string(options_.max_sample_batch);
  } else if (count == 0 && cost == 0) {
    problem = "batchSize 0 without a limiterCost asks for nothing; allowed: batchSize 1 to " +
              std::to_string(options_.max_sample_batch) + ", or 0 with a limiterCost";
  }
  if (!problem.empty()) {
    ++counters_.rejected;
    reply_error(identity, "sample", problem, 0, 0, s.getRequestId());
    return;
  }
  if (refuse_over_bound(identity, s.getRequestId())) return;
  admission_.park_sample({std::move(identity), s.getRequestId(), count, cost, now_seconds()});
}

bool ShardServer::refuse_over_bound(const zmq::message_t& identity, uint64_t request_id) {
  const SampleBounds& b = admission_.sample_bounds();
  std::string problem;
  switch (admission_.sample_refusal(identity)) {
    case Admission::SampleRefusal::kNone:
      return false;
    case Admission::SampleRefusal::kPeer:
      problem = "this client has " + std::to_string(b.per_peer) +
                " sample requests waiting on the rate limiter already (limit per client " +
                std::to_string(b.per_peer) + "); keep fewer in flight";
      break;
    case Admission::SampleRefusal::kTotal:
      problem = "shard busy: " + std::to_string(admission_.pending_samples()) +
                " sample requests wait on the rate limiter (limit " + std::to_string(b.total) + "); ask again later";
      break;
  }
  ++counters_.rejected;
  ++counters_.refused_samples;
  reply_error(identity, "sample", problem, 0, 0, request_id, /*retryable=*/true);
  return true;
}

void ShardServer::expire_samples() {
  const double now = now_seconds();
  const double timeout = admission_.sample_bounds().timeout_s;
  counters_.expired_samples += admission_.expire_samples(now, [&](PendingSample& p) {
    reply_error(p.identity, "sample",
                "sample request " + std::to_string(p.request_id) + " waited " + fmt::format("{:.1f}", now - p.since) +
                    " s on the rate limiter (limit " + fmt::format("{:.1f}", timeout) + " s); dropped, ask again",
                0, 0, p.request_id, /*retryable=*/true);
  });
}

std::string ShardServer::actor_problem(uint32_t actor) const {
  if (actor < options_.max_actors) return "";
  return "actorId " + std::to_string(actor) + " not allowed; allowed: 0 to " + std::to_string(options_.max_actors - 1) +
         " (the run's topology.actors is " + std::to_string(options_.max_actors) + ")";
}

void ShardServer::handle_insert(zmq::message_t& identity, std::string_view client,
                                std::unique_ptr<bus::InboundMessage>& message, proto::TransitionBatch::Reader batch) {
  const uint32_t actor = batch.getActorId();
  const uint64_t sequence = batch.getSequence();
  std::string problem = check_insert(batch);
  if (problem.empty()) {  // values first: a poisoned batch is counted as such whoever sent it
    problem = wire::check_bounds(batch, options_.bounds.max_abs_reward, options_.bounds.max_abs_obs);
    if (!problem.empty()) ++counters_.rejected_values;
  }
  if (problem.empty()) problem = actor_problem(actor);
  if (problem.empty() && sequence >= (uint64_t(1) << 40)) problem = "sequence above the limit 2^40 - 1";
  if (!problem.empty()) {
    ++counters_.rejected;
    reply_error(identity, "insert", "insert rejected: " + problem, actor, sequence);
    return;
  }
  if (refuse_takeover(identity, client, "insert", actor, sequence)) return;
  const uint64_t incarnation = batch.getWriterIncarnation();
  const DeliveryStreams::Decision d = streams_.classify(actor, sequence, incarnation);
  switch (d.verdict) {
    case DeliveryStreams::Verdict::kForeign:
      ++counters_.rejected;
      reply_error(identity, "insert",
                  "insert from writer incarnation " + std::to_string(incarnation) + " of actor " +
                      std::to_string(actor) + ", whose stream now belongs to incarnation " + std::to_string(d.owner) +
                      " (a restarted actor, or two actors with one id)",
                  actor, sequence);
      return;
    case DeliveryStreams::Verdict::kStoredBefore:  // a resend after a lost acknowledgement
      ++counters_.duplicates;
      queue_ack(identity, actor, sequence, true);
      return;
    case DeliveryStreams::Verdict::kParked:  // the parked copy is acknowledged, to the sender's current socket
      ++counters_.resent_while_parked;
      admission_.redirect(actor, sequence, identity);
      return;
    case DeliveryStreams::Verdict::kGap: {  // this batch is dropped; it will be resent
      ++counters_.resend_requests;
      capnp::MallocMessageBuilder reply;
      auto r = reply.initRoot<proto::ReplayReply>().initResend();
      r.setActorId(actor);
      r.setFromSequence(d.expected);
      send(identity, reply);
      return;
    }
    case DeliveryStreams::Verdict::kNext:
      break;
  }
  if (admission_.full()) {
    ++counters_.rejected;
    reply_error(identity, "insert",
                "shard busy: " + std::to_string(admission_.pending_inserts()) +
                    " insert messages already wait on the rate limiter (limit " +
                    std::to_string(options_.max_pending_inserts) + "); keep fewer batches in flight",
                actor, sequence);
    return;
  }
  streams_.accept(actor);
  admission_.park_insert({std::move(identity), std::move(message), actor, sequence, batch.getCount(), now_seconds()});
}

bool ShardServer::refuse_takeover(const zmq::message_t& identity, std::string_view client, const char* kind,
                                  uint32_t actor, uint64_t sequence) {
  if (streams_.claim(actor, client)) return false;
  ++counters_.rejected;
  ++counters_.refused_takeovers;
  // Nothing about the stream (its position, its owner) goes to a client it does not belong to.
  reply_error(identity, kind,
              std::string(kind) + " for actor " + std::to_string(actor) + " refused: its stream belongs to the client that " +
                  "opened it, not to " + (client.empty() ? std::string("this unauthenticated client") : "client " + std::string(client)) +
                  " (one actor id per client key; takeover attempt " + std::to_string(counters_.refused_takeovers) + ")",
              actor, sequence);
  return true;
}

void ShardServer::handle_hello(const zmq::message_t& identity, std::string_view client, bus::InboundMessage& message,
                               proto::Hello::Reader hello) {
  // Bounded streams: a flood of hellos for made-up actor ids cannot grow memory, the
  // journal or the snapshot past the run's actors (the snapshot reader refuses 2^24).
  if (const std::string problem = actor_problem(hello.getActorId()); !problem.empty()) {
    ++counters_.rejected;
    reply_error(identity, "hello", "hello refused: " + problem, hello.getActorId());
    return;
  }
  if (refuse_takeover(identity, client, "hello", hello.getActorId(), 0)) return;
  const DeliveryStreams::Welcome welcome = streams_.hello(hello.getActorId(), hello.getWriterIncarnation());
  // Committed (durable before the welcome), unless it changed nothing: a repeated hello
  // costs no journal record and no fdatasync.
  if (durability_ && welcome.changed) durability_->record_hello(message.bytes());
  capnp::MallocMessageBuilder reply;
  auto w = reply.initRoot<proto::ReplayReply>().initWelcome();
  w.setActorId(hello.getActorId());
  w.setNextSequence(welcome.next_sequence);
  w.setTransitions(welcome.transitions);
  send(identity, reply);
}

void ShardServer::handle_priorities(const zmq::message_t& identity, bus::InboundMessage& message,
                                    proto::PriorityUpdate::Reader update) {
  const auto keys = update.getKeys();
  const auto priorities = update.getPriorities();
  std::string problem;
  if (!table_.selector().prioritized()) {
    problem = "this shard's selector is uniform; priorities are accepted only with replay.selector = \"prioritized\"";
  } else if (keys.size() != priorities.size()) {
    problem = std::to_string(keys.size()) + " keys but " + std::to_string(priorities.size()) + " priorities; they must match";
  } else if (keys.size() > options_.max_sample_batch) {
    problem = std::to_string(keys.size()) + " priorities in one update; allowed: up to " +
              std::to_string(options_.max_sample_batch);
  } else {
    for (uint32_t i = 0; i < priorities.size(); ++i) {
      const double p = priorities[i];
      if (!std::isfinite(p) || p < 0) {
        problem = "priority " + std::to_string(i) + " is " + std::to_string(p) + "; priorities must be finite and >= 0";
        break;
      }
    }
  }
  if (!problem.empty()) {
    ++counters_.rejected;
    reply_error(identity, "priorities", "priority update rejected (nothing applied): " + problem);
    return;
  }
  const auto [updated, stale] = apply_priorities(update);
  if (durability_) durability_->record_priorities(message.bytes());
  capnp::MallocMessageBuilder reply;
  auto ack = reply.initRoot<proto::ReplayReply>().initPriorityAck();
  ack.setUpdated(updated);
  ack.setStale(stale);
  send(identity, reply);
}

std::pair<uint32_t, uint32_t> ShardServer::apply_priorities(proto::PriorityUpdate::Reader update) {
  const auto keys = update.getKeys();
  const auto priorities = update.getPriorities();
  uint32_t updated = 0, stale = 0;
  for (uint32_t i = 0; i < keys.size(); ++i) {
    const int64_t slot = table_.slot_of(keys[i]);
    if (slot < 0) {
      ++stale;
      continue;
    }
    table_.selector().set_priority(slot, priorities[i]);
    ++updated;
  }
  counters_.priority_updates += updated;
  counters_.stale_updates += stale;
  return {updated, stale};
}

void ShardServer::drain_pending() {
  admission_.drain([this] { return table_.size(); },
                   [this](PendingInsert& p) {
                     // Validated on arrival (check_batch), so the arrays have the right lengths.
                     store(p.message->root<proto::ReplayRequest>().getInsert());
                     if (durability_) durability_->record_insert(p.message->bytes());
                     queue_ack(p.identity, p.actor, p.sequence, false);
                   },
                   [this](PendingSample& p) { answer_sample(p.identity, p.request_id, p.count, p.cost); });
  counters_.insert_blocked_s = admission_.insert_blocked_seconds();
  counters_.sample_blocked_s = admission_.sample_blocked_seconds();
}

void ShardServer::store(proto::TransitionBatch::Reader batch) {
  const auto obs = wire::floats(batch.getObservations());
  const auto next = wire::floats(batch.getNextObservations());
  const auto act = wire::floats(batch.getActions());
  const auto rew = wire::floats(batch.getRewards());
  const auto disc = wire::floats(batch.getDiscounts());
  const auto term = batch.getTerminated();
  const auto trunc = batch.getTruncated();
  const size_t od = size_t(options_.obs_dim), ad = size_t(options_.action_dim);
  const uint32_t n = batch.getCount();
  const uint64_t origin = pack_origin(batch.getActorId(), batch.getSequence());
  if (table_.frame_layout().images()) {
    // Validated on arrival (check_insert): whole frames, indices naming them.
    const auto data = batch.getFrames();
    std::span<const uint8_t> frames{data.begin(), data.size()};
    if (batch.getFramesZstd()) {
      std::string problem;
      frames = decompressor_->decompress(frames, problem);
      if (!problem.empty()) throw std::runtime_error("a stored insert's frames cannot be read again: " + problem);
    }
    table_.add_frames(frames);
    const auto stack = size_t(options_.frames.stack);
    const auto obs_frames = wire::indices(batch.getObservationFrames());
    const auto next_frames = wire::indices(batch.getNextObservationFrames());
    for (uint32_t i = 0; i < n; ++i) {
      table_.insert({{}, act.subspan(i * ad, ad), rew[i], disc[i], {}, term[i], trunc[i],
                     obs_frames.subspan(i * stack, stack), next_frames.subspan(i * stack, stack)},
                    origin);
    }
  } else {
    for (uint32_t i = 0; i < n; ++i) {
      table_.insert({obs.subspan(i * od, od), act.subspan(i * ad, ad), rew[i], disc[i],
                     next.subspan(i * od, od), term[i], trunc[i]},
                    origin);
    }
  }
  admission_.limiter().record_insert(n);
  ++counters_.insert_batches;
  streams_.stored(batch.getActorId(), batch.getSequence(), batch.getWriterIncarnation(), n);
}

std::string ShardServer::check_insert(proto::TransitionBatch::Reader batch) {
  wire::FrameCheck frames{uint32_t(options_.frames.frame_bytes), uint64_t(options_.frames.frame_capacity), true};
  if (frames.frame_bytes > 0 && batch.getFramesZstd()) {
    // Decompressed once here to be checked (what they hold decides which indices are valid),
    // and again when stored: a parked insert keeps only its message.
    std::string problem;
    const auto data = batch.getFrames();
    frames.decompressed_bytes = decompressor_->decompress({data.begin(), data.size()}, problem).size();
    if (!problem.empty()) return problem;
  }
  return wire::check_batch(batch, uint32_t(options_.obs_dim), uint32_t(options_.action_dim), options_.max_insert_batch,
                           frames);
}

void ShardServer::queue_ack(const zmq::message_t& identity, uint32_t actor, uint64_t sequence, bool duplicate) {
  zmq::message_t id(identity.data(), identity.size());
  acks_.push_back({std::move(id), actor, sequence, duplicate});
}

void ShardServer::commit_and_acknowledge() {
  if (durability_) durability_->commit();
  for (auto& a : acks_) {
    capnp::MallocMessageBuilder reply;
    auto ack = reply.initRoot<proto::ReplayReply>().initInsertAck();
    ack.setActorId(a.actor);
    ack.setSequence(a.sequence);
    ack.setShardInserts(uint64_t(table_.inserts()));
    ack.setDuplicate(a.duplicate);
    send(a.identity, reply);
  }
  acks_.clear();
}

void ShardServer::maybe_snapshot(bool final) {
  if (!durability_) return;
  if (final) {
    durability_->final_snapshot();
  } else {
    durability_->maybe_snapshot();
  }
  counters_.snapshots = durability_->snapshots();
  counters_.max_snapshot_pause_s = durability_->max_snapshot_pause_s();
}

void ShardServer::answer_sample(const zmq::message_t& identity, uint64_t request_id, uint32_t count, double cost) {
  const size_t od = size_t(options_.obs_dim), ad = size_t(options_.action_dim);
  std::span<int64_t> slots(slots_.data(), count);
  std::span<double> probabilities(probabilities_.data(), count);
  if (count > 0) table_.sample(rng_, slots, probabilities);
  admission_.limiter().record_sample(cost);
  counters_.samples += count;
  ++counters_.sample_batches;

  capnp::MallocMessageBuilder reply(reply_scratch_.first_segment());
  auto s = reply.initRoot<proto::ReplayReply>().initSample();
  s.setRequestId(request_id);
  s.setShardInserts(uint64_t(table_.inserts()));
  s.setShardSize(uint64_t(table_.size()));
  s.setShardMass(table_.selector().mass(table_.size()));
  if (table_.size() > 0) s.setMinWeight(table_.selector().min_weight(table_.size()));
  s.setIncarnation(incarnation_);
  s.setSampleCredit(admission_.limiter().sample_credit());
  auto b = s.initBatch();
  b.setCount(count);
  b.setObsDim(uint32_t(od));
  b.setActionDim(uint32_t(ad));
  if (table_.frame_layout().images()) {
    put_frames(b, slots);
  } else {
    auto obs = wire::floats(b.initObservations(uint32_t(count * od)));
    auto next = wire::floats(b.initNextObservations(uint32_t(count * od)));
    for (uint32_t i = 0; i < count; ++i) {
      std::ranges::copy(table_.observation(slots[i]), obs.begin() + i * od);
      std::ranges::copy(table_.next_observation(slots[i]), next.begin() + i * od);
    }
  }
  auto act = wire::floats(b.initActions(uint32_t(count * ad)));
  auto rew = wire::floats(b.initRewards(count));
  auto disc = wire::floats(b.initDiscounts(count));
  auto term = b.initTerminated(count);
  auto trunc = b.initTruncated(count);
  auto keys = s.initKeys(count);
  auto probs = s.initProbabilities(count);
  for (uint32_t i = 0; i < count; ++i) {
    const int64_t slot = slots[i];
    std::ranges::copy(table_.action(slot), act.begin() + i * ad);
    rew[i] = table_.reward(slot);
    disc[i] = table_.discount(slot);
    term.set(i, table_.terminated(slot));
    trunc.set(i, table_.truncated(slot));
    keys.set(i, table_.key(slot));
    probs.set(i, probabilities[i]);
  }
  send(identity, reply);
}

void ShardServer::put_frames(proto::TransitionBatch::Builder b, std::span<const int64_t> slots) {
  // Each drawn transition's frames once: its two stacks share all but n_step of theirs.
  const int stack = options_.frames.stack;
  const auto frame_bytes = size_t(options_.frames.frame_bytes);
  const auto count = uint32_t(slots.size());
  const auto obs_frames = wire::indices(b.initObservationFrames(count * uint32_t(stack)));
  const auto next_frames = wire::indices(b.initNextObservationFrames(count * uint32_t(stack)));
  uint32_t frames = 0;
  for (int pass = 0; pass < 2; ++pass) {
    std::span<uint8_t> out;
    if (pass == 1) {
      b.setFrameBytes(uint32_t(frame_bytes));
      auto data = b.initFrames(uint32_t(frames * frame_bytes));
      out = {data.begin(), data.size()};
    }
    frames = 0;
    for (uint32_t i = 0; i < count; ++i) {
      const uint32_t first = frames;  // this transition's frames start here
      for (int k = 0; k < 2 * stack; ++k) {
        const uint64_t id = table_.frame_id(slots[i], k >= stack, k % stack);
        uint32_t index = first;
        while (index < frames && frame_ids_[index] != id) ++index;
        if (index == frames) {
          frame_ids_[frames++] = id;
          if (pass == 1) std::ranges::copy(table_.frame(id), out.begin() + index * frame_bytes);
        }
        if (pass == 1) (k < stack ? obs_frames : next_frames)[i * size_t(stack) + size_t(k % stack)] = index;
      }
    }
  }
}

void ShardServer::answer_stats(const zmq::message_t& identity) {
  capnp::MallocMessageBuilder reply;
  fill_stats(reply.initRoot<proto::ReplayReply>().initStats());
  send(identity, reply);
}

void ShardServer::fill_stats(proto::ReplayStats::Builder s) const {
  s.setShardIndex(uint32_t(options_.index));
  s.setSize(uint64_t(table_.size()));
  s.setCapacity(uint64_t(table_.capacity()));
  s.setFramesInUse(table_.frames_in_use());
  s.setFrameCapacity(uint64_t(table_.frame_layout().frame_capacity));
  s.setInserts(uint64_t(table_.inserts()));
  s.setSamples(counters_.samples);
  s.setInsertBatches(counters_.insert_batches);
  s.setSampleBatches(counters_.sample_batches);
  s.setRejected(counters_.rejected);
  s.setRejectedValues(counters_.rejected_values);
  s.setDuplicates(counters_.duplicates);
  s.setResentWhileParked(counters_.resent_while_parked);
  s.setRefusedSamples(counters_.refused_samples);
  s.setExpiredSamples(counters_.expired_samples);
  s.setSamplePeers(uint32_t(admission_.sample_peers()));
  s.setInsertBlockedSeconds(counters_.insert_blocked_s);
  s.setSampleBlockedSeconds(counters_.sample_blocked_s);
  s.setPendingInserts(uint32_t(admission_.pending_inserts()));
  s.setPendingSamples(uint32_t(admission_.pending_samples()));
  s.setUptimeSeconds(now_seconds() - started_);
  s.setMemoryBytes(uint64_t(table_.memory_bytes() + admission_.pending_bytes() + admission_.parked_sample_bytes() +
                            streams_.memory_bytes() + reply_scratch_.size_bytes()));
  s.setSelector(table_.selector().prioritized() ? "prioritized" : "uniform");
  s.setMass(table_.selector().mass(table_.size()));
  s.setPriorityUpdates(counters_.priority_updates);
  s.setStaleUpdates(counters_.stale_updates);
  s.setDurable(durability_ != nullptr);
  if (durability_) {
    const Journal& journal = durability_->journal();
    s.setJournalBytes(journal.bytes_written());
    s.setCommits(journal.commits());
    s.setCommitSeconds(journal.commit_seconds());
  }
  s.setSnapshots(counters_.snapshots);
  s.setSnapshotPauseSeconds(counters_.max_snapshot_pause_s);
  s.setRecoveredItems(counters_.recovered_items);
  s.setResendRequests(counters_.resend_requests);
  s.setIncarnation(incarnation_);
  if (options_.security) s.setRefusedClients(options_.security->refused());
  s.setRefusedTakeovers(counters_.refused_takeovers);
  s.setSampleCredit(admission_.limiter().sample_credit());
  s.setUnansweredRefusals(counters_.unanswered_refusals);
}

void ShardServer::reply_error(const zmq::message_t& identity, const std::string& kind,
                              const std::string& reason, uint32_t actor, uint64_t sequence,
                              uint64_t request_id, bool retryable) {
  // A flood of bad requests must not grow the log as fast: a line a second per kind.
  LogLimiter& limiter = warnings_[kind];
  if (limiter.admit()) {
    spdlog::warn("shard {}: rejected {} request: {}{}", options_.index, kind, reason, limiter.unmentioned());
  }
  if (!retryable && !refusal_replies_.admit(std::string_view(identity.data<char>(), identity.size()), now_seconds())) {
    ++counters_.unanswered_refusals;
    return;
  }
  capnp::MallocMessageBuilder reply;
  auto e = reply.initRoot<proto::ReplayReply>().initError();
  e.setReason(reason);
  e.setRequestKind(kind);
  e.setActorId(actor);
  e.setSequence(sequence);
  e.setRequestId(request_id);
  e.setRetryable(retryable);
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
