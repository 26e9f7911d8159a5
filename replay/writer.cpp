#include "replay/writer.h"

#include <algorithm>
#include <cstring>
#include <random>
#include <spdlog/spdlog.h>

#include "common/clock.h"
#include "common/wire.h"
#include "polyak/proto/replay.capnp.h"

namespace polyak::replay {

ReplayWriter::ReplayWriter(zmq::context_t& context, const WriterOptions& o)
    : options_(o),
      shards_(o.endpoints.size()),
      incarnation_(std::random_device{}() | (uint64_t(std::random_device{}()) << 32) | 1),
      obs_(size_t(o.send_batch) * o.obs_dim),
      actions_(size_t(o.send_batch) * o.action_dim),
      rewards_(o.send_batch),
      discounts_(o.send_batch),
      next_obs_(size_t(o.send_batch) * o.obs_dim),
      terminated_(o.send_batch),
      truncated_(o.send_batch),
      scratch_(size_t(o.send_batch) * (2 * o.obs_dim + o.action_dim + 4) * 4 + 1024) {
  if (o.endpoints.empty()) throw std::invalid_argument("replay writer needs at least one shard endpoint");
  if (o.routing != "round_robin" && o.routing != "by_actor") {
    throw std::invalid_argument("replay routing '" + o.routing + "' unknown; allowed: round_robin, by_actor");
  }
  if (o.send_batch < 1 || o.max_in_flight < 1 || !(o.resend_after_s > 0)) {
    throw std::invalid_argument("replay writer needs send_batch >= 1, max_in_flight >= 1, resend_after_s > 0");
  }
  for (const auto& endpoint : o.endpoints) {
    auto& s = sockets_.emplace_back(context, zmq::socket_type::dealer);
    bus::configure_socket(s, 1000, 1000);
    bus::connect(s, endpoint, o.security);
  }
  for (auto& s : sockets_) poll_items_.push_back({s.handle(), 0, ZMQ_POLLIN, 0});
  for (size_t i = 0; i < sockets_.size(); ++i) hello(int(i));
  // Round robin starts at the actor's own shard so the first batches do not all go to 0.
  next_shard_ = int(o.actor_id % o.endpoints.size());
  if (!o.ledger_path.empty()) {
    // Appended to: a restarted actor continues its predecessor's ledger.
    ledger_ = std::fopen(o.ledger_path.c_str(), "a");
    if (!ledger_) throw std::runtime_error("cannot write the acknowledgement ledger " + o.ledger_path);
    if (std::ftell(ledger_) == 0) std::fprintf(ledger_, "actor,shard,sequence,count\n");
  }
}

ReplayWriter::~ReplayWriter() {
  if (ledger_) std::fclose(ledger_);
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
  auto has_room = [&](int s) { return shards_[s].welcomed && int(shards_[s].unacked.size()) < options_.max_in_flight; };
  // Round robin passes over a shard whose window is full (down, or slow) to the next one
  // with room: the actor goes on while a shard is away. by_actor waits for its own shard.
  if (options_.routing == "round_robin") {
    for (int k = 0; k < int(shards_.size()) && !has_room(next_shard_); ++k) next_shard_ = (next_shard_ + 1) % int(shards_.size());
  }
  if (!has_room(next_shard_)) return false;
  Shard& shard = shards_[next_shard_];
  const uint32_t n = uint32_t(buffered_);
  capnp::MallocMessageBuilder message(scratch_.first_segment());
  auto b = message.initRoot<proto::ReplayRequest>().initInsert();
  b.setActorId(options_.actor_id);
  b.setWriterIncarnation(incarnation_);
  b.setSequence(shard.next_sequence);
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
  // Keep a copy until acknowledged (buffers are recycled: no allocation once warm).
  std::vector<std::byte> copy;
  if (!shard.spare.empty()) {
    copy = std::move(shard.spare.back());
    shard.spare.pop_back();
  }
  copy.resize(frame.size());
  std::memcpy(copy.data(), frame.data(), frame.size());
  if (!sockets_[next_shard_].send(frame, zmq::send_flags::dontwait)) {
    shard.spare.push_back(std::move(copy));
    return false;
  }
  shard.unacked.push_back({shard.next_sequence, n, std::move(copy)});
  if (shard.unacked.size() == 1) shard.last_heard = now_seconds();
  ++shard.next_sequence;
  buffered_ = 0;
  if (options_.routing == "round_robin") next_shard_ = (next_shard_ + 1) % int(sockets_.size());
  return true;
}

void ReplayWriter::resend(int index, uint64_t from_sequence) {
  Shard& shard = shards_[index];
  for (const auto& m : shard.unacked) {
    if (m.sequence < from_sequence) continue;
    zmq::message_t frame(m.frame.data(), m.frame.size());
    if (!sockets_[index].send(frame, zmq::send_flags::dontwait)) break;  // queue full: the timer retries
    ++resent_;
  }
  shard.last_heard = now_seconds();
}

void ReplayWriter::renumber(int index, uint64_t from, uint64_t oldest) {
  // The shard lost batches it had acknowledged (its journal did not survive: durability
  // "os" after a machine crash, or a wiped data directory). They are gone; what is still
  // unacknowledged continues the shard's stream from where it now stands.
  Shard& shard = shards_[index];
  spdlog::error("replay shard {} lost acknowledged batches {} to {} of actor {} (its journal did not survive); "
                "continuing from batch {}", index, from, oldest - 1, options_.actor_id, from);
  uint64_t sequence = from;
  for (auto& m : shard.unacked) {
    zmq::message_t old(m.frame.data(), m.frame.size());
    bus::InboundMessage message(std::move(old));
    capnp::MallocMessageBuilder builder;
    bus::decode([&] { builder.setRoot(message.root<proto::ReplayRequest>()); });
    builder.getRoot<proto::ReplayRequest>().getInsert().setSequence(sequence);
    auto frame = bus::to_frame(builder);
    m.frame.resize(frame.size());
    std::memcpy(m.frame.data(), frame.data(), frame.size());
    m.sequence = sequence++;
  }
  shard.next_sequence = sequence;
  lost_batches_ += oldest - from;
}

void ReplayWriter::hello(int index) {
  capnp::MallocMessageBuilder message(64);
  auto h = message.initRoot<proto::ReplayRequest>().initHello();
  h.setActorId(options_.actor_id);
  h.setWriterIncarnation(incarnation_);
  auto frame = bus::to_frame(message);
  (void)sockets_[index].send(frame, zmq::send_flags::dontwait);  // lost: resent on silence
  shards_[index].last_heard = now_seconds();
}

void ReplayWriter::resend_silent() {
  const double now = now_seconds();
  for (size_t i = 0; i < shards_.size(); ++i) {
    Shard& shard = shards_[i];
    if (!shard.welcomed) {
      if (now - shard.last_heard >= options_.resend_after_s) hello(int(i));
      continue;
    }
    if (shard.unacked.empty() || now - shard.last_heard < options_.resend_after_s) continue;
    spdlog::debug("replay shard {} silent for {:.1f} s with {} batches unacknowledged: resending", i,
                  now - shard.last_heard, shard.unacked.size());
    resend(int(i), 0);
  }
}

void ReplayWriter::receive(int index) {
  for (zmq::message_t frame; sockets_[index].recv(frame, zmq::recv_flags::dontwait);) {
    (void)handle_reply(index, std::move(frame));
  }
}

std::string ReplayWriter::handle_reply(int index, zmq::message_t frame) {
  try {
    bus::InboundMessage message(std::move(frame));
    bus::decode([&] { apply_reply(index, message.root<proto::ReplayReply>()); });
    return "";
  } catch (const bus::BadMessage& e) {
    ++rejected_replies_;
    spdlog::warn("replay shard {}: dropped a reply ({} so far): {}", index, rejected_replies_, e.what());
    return e.what();
  }
}

void ReplayWriter::apply_reply(int index, proto::ReplayReply::Reader reply) {
  Shard& shard = shards_[index];
  const std::string from_shard = "replay shard " + std::to_string(index);
  auto check_actor = [&](uint32_t actor, const char* what) {
    if (actor != options_.actor_id) {
      throw bus::BadMessage(std::string(what) + " for actor " + std::to_string(actor) + "; this writer is actor " +
                            std::to_string(options_.actor_id));
    }
  };
  switch (reply.which()) {
    case proto::ReplayReply::WELCOME: {
      auto w = reply.getWelcome();
      check_actor(w.getActorId(), "welcome");
      if (w.getNextSequence() >= (uint64_t(1) << 40)) throw bus::BadMessage("welcome with a sequence above 2^40 - 1");
      if (w.getNextSequence() == 0 && w.getTransitions() != 0) {
        throw bus::BadMessage("welcome with " + std::to_string(w.getTransitions()) + " transitions stored but no batch");
      }
      if (shard.welcomed) break;  // an answer to a repeated hello
      shard.welcomed = true;
      shard.next_sequence = w.getNextSequence();
      shard.previous_transitions = w.getTransitions();
      break;
    }
    case proto::ReplayReply::INSERT_ACK: {
      auto ack = reply.getInsertAck();
      const uint64_t sequence = ack.getSequence();
      check_actor(ack.getActorId(), "acknowledgement");
      if (!shard.welcomed) throw bus::BadMessage("acknowledgement before the welcome");
      if (sequence >= shard.next_sequence) {
        throw bus::BadMessage("acknowledgement of batch " + std::to_string(sequence) + ", never sent (next is " +
                              std::to_string(shard.next_sequence) + ")");
      }
      shard.shard_inserts = ack.getShardInserts();
      auto it = std::ranges::find_if(shard.unacked, [&](const InFlight& m) { return m.sequence == sequence; });
      if (it == shard.unacked.end()) break;  // a second ack for a resent batch
      shard.acked_transitions += it->count;
      if (ledger_) {
        // Flushed line by line: the ledger must hold every acknowledgement even if this
        // process is killed the next moment.
        std::fprintf(ledger_, "%u,%d,%llu,%u\n", options_.actor_id, index, static_cast<unsigned long long>(it->sequence),
                     it->count);
        std::fflush(ledger_);
      }
      shard.spare.push_back(std::move(it->frame));
      shard.unacked.erase(it);
      break;
    }
    case proto::ReplayReply::RESEND: {
      auto r = reply.getResend();
      const uint64_t from = r.getFromSequence();
      check_actor(r.getActorId(), "resend request");
      if (!shard.welcomed) throw bus::BadMessage("resend request before the welcome");
      if (from > shard.next_sequence) {
        throw bus::BadMessage("resend request from batch " + std::to_string(from) + ", never sent (next is " +
                              std::to_string(shard.next_sequence) + ")");
      }
      const double now = now_seconds();
      // Every message that overtook the gap triggers the same request: answer it once.
      if (from == shard.last_resend_from && now - shard.last_resend_at < options_.resend_after_s) break;
      spdlog::info("{} expects batch {} again (it restarted): resending {} batches", from_shard, from,
                   shard.unacked.size());
      shard.last_resend_from = from;
      shard.last_resend_at = now;
      const uint64_t oldest = shard.unacked.empty() ? shard.next_sequence : shard.unacked.front().sequence;
      if (from < oldest) renumber(index, from, oldest);
      resend(index, from);
      break;
    }
    case proto::ReplayReply::ERROR: {
      auto e = reply.getError();
      const std::string kind = e.getRequestKind().cStr();
      const uint64_t sequence = e.getSequence();
      const std::string reason = e.getReason().cStr();
      const bool in_flight = kind == "insert" && e.getActorId() == options_.actor_id &&
                             std::ranges::any_of(shard.unacked, [&](const InFlight& m) { return m.sequence == sequence; });
      if (!in_flight) {
        throw bus::BadMessage("error reply about no batch in flight (" + kind + " request, sequence " +
                              std::to_string(sequence) + "): " + reason);
      }
      throw std::runtime_error(from_shard + " rejected insert " + std::to_string(sequence) + ": " + reason);
    }
    default:
      throw bus::BadMessage("unexpected reply kind " + std::to_string(unsigned(reply.which())) +
                            "; inserts get welcome, insertAck, resend or error");
  }
  shard.last_heard = now_seconds();
}

void ReplayWriter::wait(int timeout_ms) {
  const double start = now_seconds();
  for (size_t i = 0; i < sockets_.size(); ++i) receive(int(i));
  resend_silent();
  if (try_send() || timeout_ms == 0) return;
  bus::poll(poll_items_.data(), poll_items_.size(), timeout_ms);
  for (size_t i = 0; i < sockets_.size(); ++i) receive(int(i));
  try_send();
  blocked_s_ += now_seconds() - start;
}

int ReplayWriter::in_flight() const {
  int n = 0;
  for (const auto& s : shards_) n += int(s.unacked.size());
  return n;
}

uint64_t ReplayWriter::sent_batches() const {
  uint64_t n = 0;
  for (const auto& s : shards_) n += s.next_sequence;
  return n;
}

bool ReplayWriter::welcomed() const {
  return std::ranges::all_of(shards_, [](const Shard& s) { return s.welcomed; });
}

uint64_t ReplayWriter::previous_transitions() const {
  uint64_t n = 0;
  for (const auto& s : shards_) n += s.previous_transitions;
  return n;
}

uint64_t ReplayWriter::acknowledged_transitions() const {
  uint64_t n = 0;
  for (const auto& s : shards_) n += s.acked_transitions;
  return n;
}

void ReplayWriter::flush(const std::atomic<bool>& stop) {
  while (!stop.load() && (buffered_ > 0 || in_flight() > 0)) {
    for (size_t i = 0; i < sockets_.size(); ++i) receive(int(i));
    resend_silent();
    if (try_send(true)) continue;
    bus::poll(poll_items_.data(), poll_items_.size(), 20);
  }
  if (ledger_) std::fflush(ledger_);
}

}  // namespace polyak::replay
