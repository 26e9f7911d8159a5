#include "replay/writer.h"

#include <algorithm>
#include <cstring>
#include <random>
#include <spdlog/spdlog.h>

#include "common/clock.h"
#include "common/crc32c.h"
#include "common/wire.h"
#include "polyak/proto/replay.capnp.h"

namespace polyak::replay {
namespace {

// The words of an insert message of a whole send_batch: the lists' values (a bool list
// rounds up to whole words; image observations: up to two stacks of distinct frames a
// transition, and their indices) and room for the struct, the pointers and list headers;
// the segment table's word first.
size_t message_words(const WriterOptions& o) {
  const auto n = size_t(o.send_batch);
  // Compressed frames can outgrow raw ones by zstd's bound: under 1/128 more.
  const size_t frames = 2 * size_t(o.obs_dim / std::max(o.frame_bytes, 1)) * size_t(o.frame_bytes);
  const size_t observations = o.frame_bytes > 0 ? frames + frames / 128 + 2 * size_t(o.obs_dim / o.frame_bytes) * 4 + 64
                                                : 2 * size_t(o.obs_dim) * 4;
  return 1 + n * (observations + (size_t(o.action_dim) + 2) * 4) / 8 + 1 + n / 32 + 64;
}

}  // namespace

ReplayWriter::ReplayWriter(zmq::context_t& context, const WriterOptions& o)
    : options_(o),
      shards_(o.endpoints.size()),
      connections_(context, o.endpoints, o.security, "replay writer"),
      incarnation_(std::random_device{}() | (uint64_t(std::random_device{}()) << 32) | 1),
      frame_words_(message_words(o)) {
  if (o.send_batch < 1 || o.max_in_flight < 1 || !(o.resend_after_s > 0) || o.frame_bytes < 0 ||
      (o.frame_bytes > 0 && o.obs_dim % o.frame_bytes != 0)) {
    throw std::invalid_argument("replay writer needs send_batch >= 1, max_in_flight >= 1, resend_after_s > 0 and "
                                "observations of whole frames");
  }
  if (o.frame_bytes > 0) {
    stack_ = o.obs_dim / o.frame_bytes;
    batch_frames_.resize(size_t(o.send_batch) * 2 * size_t(stack_) * size_t(o.frame_bytes));
    batch_frame_sums_.resize(size_t(o.send_batch) * 2 * size_t(stack_));
    frame_scratch_.resize(size_t(o.frame_bytes));
    if (o.compress_frames) compressor_ = std::make_unique<FrameCompressor>(batch_frames_.size());
  }
  for (int i = 0; i < connections_.size(); ++i) hello(i);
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
  // ZeroMQ may still hold frames (queued on a socket, or held by an inproc peer): the last
  // of it to let go deletes them.
  for (Frame* f : frames_) release(f);
}

void ReplayWriter::release(Frame* frame) {
  if (frame->refs.fetch_sub(1, std::memory_order_acq_rel) == 1) delete frame;
}

ReplayWriter::Frame::Frame(size_t n) : words(kj::heapArray<capnp::word>(n)) {
  std::memset(words.begin(), 0, n * sizeof(capnp::word));
}

ReplayWriter::Frame* ReplayWriter::take_frame() {
  Frame* frame = nullptr;
  // Free and no longer held by ZeroMQ: only the writer's reference left.
  const auto it = std::ranges::find_if(free_frames_, [](Frame* f) { return f->refs.load(std::memory_order_acquire) == 1; });
  if (it != free_frames_.end()) {
    frame = *it;
    free_frames_.erase(it);
  } else {
    frame = frames_.emplace_back(new Frame(frame_words_));
  }
  frame->message.reset();  // re-zeroes what the last message used
  std::memset(frame->words.begin(), 0, sizeof(capnp::word));  // the segment table
  frame->message.emplace(frame->words.slice(1, frame->words.size()));
  return frame;
}

// Starts the message of the next batch with lists for a whole send_batch: add() writes
// each transition straight into them.
void ReplayWriter::start_batch() {
  building_ = take_frame();
  auto b = building_->message->initRoot<proto::ReplayRequest>().initInsert();
  b.setActorId(options_.actor_id);
  b.setWriterIncarnation(incarnation_);
  b.setObsDim(uint32_t(options_.obs_dim));
  b.setActionDim(uint32_t(options_.action_dim));
  const auto n = uint32_t(options_.send_batch);
  Frame& f = *building_;
  if (options_.frame_bytes > 0) {
    f.obs_frames = wire::indices(b.initObservationFrames(n * uint32_t(stack_))).data();
    f.next_frames = wire::indices(b.initNextObservationFrames(n * uint32_t(stack_))).data();
    batch_frame_count_ = 0;
  } else {
    f.obs = wire::floats(b.initObservations(n * options_.obs_dim)).data();
    f.next_obs = wire::floats(b.initNextObservations(n * options_.obs_dim)).data();
  }
  f.actions = wire::floats(b.initActions(n * options_.action_dim)).data();
  f.rewards = wire::floats(b.initRewards(n)).data();
  f.discounts = wire::floats(b.initDiscounts(n)).data();
  f.terminated = b.initTerminated(n);
  f.truncated = b.initTruncated(n);
  f.batch = b;
}

void ReplayWriter::add(const TransitionView& t) {
  if (building_ == nullptr) start_batch();
  Frame& f = *building_;
  const size_t i = size_t(buffered_), od = size_t(options_.obs_dim), ad = size_t(options_.action_dim);
  if (options_.frame_bytes > 0) {
    add_frames(t.observation, f.obs_frames + i * size_t(stack_));
    add_frames(t.next_observation, f.next_frames + i * size_t(stack_));
  } else {
    std::ranges::copy(t.observation, f.obs + i * od);
    std::ranges::copy(t.next_observation, f.next_obs + i * od);
  }
  std::ranges::copy(t.action, f.actions + i * ad);
  f.rewards[i] = t.reward;
  f.discounts[i] = t.discount;
  f.terminated.set(uint32_t(i), t.terminated);
  f.truncated.set(uint32_t(i), t.truncated);
  ++buffered_;
  if (blocked()) {
    if (options_.frame_bytes > 0) write_frames(f.batch);
    wait(0);
  }
}

uint32_t ReplayWriter::batch_frame(std::span<const float> values) {
  const auto bytes = size_t(options_.frame_bytes);
  // Observations of images are whole numbers 0..255 as floats (actor/envs/env.h).
  for (size_t p = 0; p < bytes; ++p) frame_scratch_[p] = uint8_t(std::clamp(values[p], 0.0f, 255.0f) + 0.5f);
  const uint32_t sum = crc32c(0, frame_scratch_.data(), bytes);
  // Newest first: a stack's frames were mostly the previous transition's.
  for (uint32_t k = batch_frame_count_; k-- > 0;) {
    if (batch_frame_sums_[k] == sum && std::memcmp(&batch_frames_[k * bytes], frame_scratch_.data(), bytes) == 0) return k;
  }
  const uint32_t k = batch_frame_count_++;
  std::memcpy(&batch_frames_[k * bytes], frame_scratch_.data(), bytes);
  batch_frame_sums_[k] = sum;
  return k;
}

void ReplayWriter::add_frames(std::span<const float> observation, uint32_t* indices) {
  const auto bytes = size_t(options_.frame_bytes);
  for (int j = 0; j < stack_; ++j) indices[j] = batch_frame(observation.subspan(size_t(j) * bytes, bytes));
}

void ReplayWriter::write_frames(proto::TransitionBatch::Builder batch) {
  batch.setFrameBytes(uint32_t(options_.frame_bytes));
  std::span<const uint8_t> bytes(batch_frames_.data(), size_t(batch_frame_count_) * size_t(options_.frame_bytes));
  if (compressor_) {
    bytes = compressor_->compress(bytes);
    batch.setFramesZstd(true);
  }
  auto data = batch.initFrames(uint32_t(bytes.size()));
  std::memcpy(data.begin(), bytes.data(), bytes.size());
}

// A frame holding the first `count` transitions of `source`, its lists exactly that long
// (a partial batch, or a batch renumbered while ZeroMQ may still be reading the original).
ReplayWriter::Frame* ReplayWriter::copy_frame(const Frame& source, uint32_t count) {
  Frame* frame = take_frame();
  const auto from = source.batch.asReader();
  auto b = frame->message->initRoot<proto::ReplayRequest>().initInsert();
  b.setActorId(from.getActorId());
  b.setWriterIncarnation(from.getWriterIncarnation());
  b.setSequence(from.getSequence());
  b.setObsDim(from.getObsDim());
  b.setActionDim(from.getActionDim());
  const size_t od = size_t(options_.obs_dim), ad = size_t(options_.action_dim);
  if (options_.frame_bytes > 0) {
    // A batch still being filled has its frames here, not yet in its message.
    const auto written = from.getFrames();
    if (written.size() == 0) {
      write_frames(b);
    } else {
      b.setFrameBytes(from.getFrameBytes());
      b.setFramesZstd(from.getFramesZstd());
      std::memcpy(b.initFrames(written.size()).begin(), written.begin(), written.size());
    }
    const size_t k = count * size_t(stack_);
    std::ranges::copy(wire::indices(from.getObservationFrames()).first(k), wire::indices(b.initObservationFrames(uint32_t(k))).begin());
    std::ranges::copy(wire::indices(from.getNextObservationFrames()).first(k), wire::indices(b.initNextObservationFrames(uint32_t(k))).begin());
  } else {
    wire::copy_into(b.initObservations(uint32_t(count * od)), wire::floats(from.getObservations()).first(count * od));
    wire::copy_into(b.initNextObservations(uint32_t(count * od)), wire::floats(from.getNextObservations()).first(count * od));
  }
  wire::copy_into(b.initActions(uint32_t(count * ad)), wire::floats(from.getActions()).first(count * ad));
  wire::copy_into(b.initRewards(count), wire::floats(from.getRewards()).first(count));
  wire::copy_into(b.initDiscounts(count), wire::floats(from.getDiscounts()).first(count));
  auto term = b.initTerminated(count);
  auto trunc = b.initTruncated(count);
  for (uint32_t i = 0; i < count; ++i) {
    term.set(i, from.getTerminated()[i]);
    trunc.set(i, from.getTruncated()[i]);
  }
  frame->batch = b;
  return frame;
}

void ReplayWriter::seal(Frame& frame, uint64_t sequence, uint32_t count) {
  frame.batch.setSequence(sequence);
  frame.batch.setCount(count);
  const auto segments = frame.message->getSegmentsForOutput();
  if (segments.size() != 1 || segments[0].begin() != frame.words.begin() + 1) {
    throw std::logic_error("replay writer: an insert message outgrew its frame (" + std::to_string(frame.words.size()) +
                           " words)");
  }
  // The segment table of a one-segment message: (segment count - 1) = 0, then its size in words.
  const uint32_t table[2] = {0, uint32_t(segments[0].size())};
  std::memcpy(frame.words.begin(), table, sizeof table);
  frame.size_bytes = (1 + segments[0].size()) * sizeof(capnp::word);
}

zmq::message_t ReplayWriter::frame_message(Frame& frame) {
  frame.refs.fetch_add(1, std::memory_order_relaxed);
  const auto zmq_done = [](void*, void* hint) { release(static_cast<Frame*>(hint)); };
  return zmq::message_t(frame.words.begin(), frame.size_bytes, zmq_done, &frame);
}

bool ReplayWriter::try_send(bool partial) {
  if (buffered_ == 0 || (!partial && buffered_ < options_.send_batch)) return false;
  auto has_room = [&](int s) { return shards_[s].welcomed && int(shards_[s].unacked.size()) < options_.max_in_flight; };
  // Round robin passes over a shard whose window is full (down, or slow) to the next one
  // with room: the actor goes on while a shard is away. by_actor waits for its own shard.
  if (options_.routing == Routing::kRoundRobin) {
    for (int k = 0; k < int(shards_.size()) && !has_room(next_shard_); ++k) next_shard_ = (next_shard_ + 1) % int(shards_.size());
  }
  if (!has_room(next_shard_)) return false;
  Shard& shard = shards_[next_shard_];
  const uint32_t n = uint32_t(buffered_);
  // A whole batch goes as it was built; a partial one (the end of the actor's budget) in a
  // copy with lists of its length, while the full-size frame stays for another try.
  Frame* frame = n == uint32_t(options_.send_batch) ? building_ : copy_frame(*building_, n);
  seal(*frame, shard.next_sequence, n);
  zmq::message_t message = frame_message(*frame);
  if (!connections_.send(next_shard_, message)) {
    if (frame != building_) free_frames_.push_back(frame);
    return false;
  }
  if (frame != building_) free_frames_.push_back(building_);  // never sent
  building_ = nullptr;
  sent_bytes_ += frame->size_bytes;
  shard.unacked.push_back({shard.next_sequence, n, frame});
  if (shard.unacked.size() == 1) shard.last_heard = now_seconds();
  ++shard.next_sequence;
  buffered_ = 0;
  if (options_.routing == Routing::kRoundRobin) next_shard_ = (next_shard_ + 1) % connections_.size();
  return true;
}

void ReplayWriter::resend(int index, uint64_t from_sequence) {
  Shard& shard = shards_[index];
  for (const auto& m : shard.unacked) {
    if (m.sequence < from_sequence) continue;
    zmq::message_t frame = frame_message(*m.frame);
    if (!connections_.send(index, frame)) break;  // queue full: the timer retries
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
    // In a copy: ZeroMQ may still be sending the old bytes.
    Frame* renumbered = copy_frame(*m.frame, m.count);
    seal(*renumbered, sequence, m.count);
    free_frames_.push_back(m.frame);
    m.frame = renumbered;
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
  (void)connections_.send(index, frame);  // lost: resent on silence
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
  for (zmq::message_t frame; connections_.receive(index, frame);) {
    (void)handle_reply(index, std::move(frame));
  }
}

ReplyOutcome ReplayWriter::handle_reply(int index, zmq::message_t frame) {
  try {
    bus::InboundMessage message(std::move(frame));
    bus::decode([&] { apply_reply(index, message.root<proto::ReplayReply>()); });
    return ReplyOutcome::taken();
  } catch (const bus::BadMessage& e) {
    ++rejected_replies_;
    if (dropped_warnings_.admit()) {
      spdlog::warn("replay shard {}: dropped a reply ({} so far): {}", index, rejected_replies_, e.what());
    }
    return ReplyOutcome::dropped(e.what());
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
    case proto::ReplayReply::INSERT_ACK:
      check_actor(reply.getInsertAck().getActorId(), "acknowledgement");
      take_ack(index, reply.getInsertAck());
      break;
    case proto::ReplayReply::RESEND:
      check_actor(reply.getResend().getActorId(), "resend request");
      take_resend(index, reply.getResend());
      break;
    case proto::ReplayReply::ERROR: {
      auto e = reply.getError();
      const std::string kind = e.getRequestKind().cStr();
      const uint64_t sequence = e.getSequence();
      const std::string reason = e.getReason().cStr();
      if (kind == "hello" && e.getActorId() == options_.actor_id && !shard.welcomed) {
        // Refused for good (an actor id outside the run, a stream another client owns):
        // resending the hello every resend_after_s would never be welcomed.
        throw std::runtime_error(from_shard + " refused hello: " + reason);
      }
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

void ReplayWriter::take_ack(int index, proto::InsertAck::Reader ack) {
  Shard& shard = shards_[index];
  const uint64_t sequence = ack.getSequence();
  if (!shard.welcomed) throw bus::BadMessage("acknowledgement before the welcome");
  if (sequence >= shard.next_sequence) {
    throw bus::BadMessage("acknowledgement of batch " + std::to_string(sequence) + ", never sent (next is " +
                          std::to_string(shard.next_sequence) + ")");
  }
  shard.shard_inserts = ack.getShardInserts();
  auto it = std::ranges::find_if(shard.unacked, [&](const InFlight& m) { return m.sequence == sequence; });
  if (it == shard.unacked.end()) return;  // a second ack for a resent batch
  shard.acked_transitions += it->count;
  if (ledger_) {
    // Flushed line by line: the ledger must hold every acknowledgement even if this
    // process is killed the next moment.
    std::fprintf(ledger_, "%u,%d,%llu,%u\n", options_.actor_id, index, static_cast<unsigned long long>(it->sequence),
                 it->count);
    std::fflush(ledger_);
  }
  free_frames_.push_back(it->frame);  // built anew once ZeroMQ lets go of it
  shard.unacked.erase(it);
}

void ReplayWriter::take_resend(int index, proto::ResendRequest::Reader r) {
  Shard& shard = shards_[index];
  const uint64_t from = r.getFromSequence();
  if (!shard.welcomed) throw bus::BadMessage("resend request before the welcome");
  if (from > shard.next_sequence) {
    throw bus::BadMessage("resend request from batch " + std::to_string(from) + ", never sent (next is " +
                          std::to_string(shard.next_sequence) + ")");
  }
  const double now = now_seconds();
  // Every message that overtook the gap triggers the same request: answer it once.
  if (from == shard.last_resend_from && now - shard.last_resend_at < options_.resend_after_s) return;
  spdlog::info("replay shard {} expects batch {} again (it restarted): resending {} batches", index, from,
               shard.unacked.size());
  shard.last_resend_from = from;
  shard.last_resend_at = now;
  const uint64_t oldest = shard.unacked.empty() ? shard.next_sequence : shard.unacked.front().sequence;
  if (from < oldest) renumber(index, from, oldest);
  resend(index, from);
}

void ReplayWriter::wait(int timeout_ms) {
  const double start = now_seconds();
  for (int i = 0; i < connections_.size(); ++i) receive(i);
  resend_silent();
  if (try_send() || timeout_ms == 0) return;
  connections_.poll(timeout_ms);
  for (int i = 0; i < connections_.size(); ++i) receive(i);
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
    for (int i = 0; i < connections_.size(); ++i) receive(i);
    resend_silent();
    if (try_send(true)) continue;
    connections_.poll(20);
  }
  if (ledger_) std::fflush(ledger_);
}

}  // namespace polyak::replay
