#include "replay/shard_durability.h"

#include <fmt/ranges.h>
#include <spdlog/spdlog.h>

#include <algorithm>
#include <cstring>
#include <stdexcept>

#include "common/bus.h"
#include "common/clock.h"
#include "replay/checkpointing/settings.h"
#include "replay/delivery_streams.h"
#include "replay/rate_limiter.h"
#include "replay/shard_snapshot.h"
#include "replay/table.h"

namespace polyak::replay {

namespace {

// Journal record types; their payloads are listed in the header. On disk: never renumber.
constexpr uint32_t kInsertRecord = 1;
constexpr uint32_t kPrioritiesRecord = 2;
constexpr uint32_t kSamplesRecord = 3;
constexpr uint32_t kHelloRecord = 4;

// What fixes the meaning of a data directory's journal and snapshots (its SETTINGS file).
std::string settings_text(const Table& table, SelectorKind selector) {
  return fmt::format("capacity {}\nobs_dim {}\naction_dim {}\nselector {}\n", table.capacity(), table.obs_dim(),
                     table.action_dim(), name_of(selector));
}

// The transitions an insert record holds (0 for the other records): what a corrupt
// journal puts at stake.
uint64_t transitions_in_record(uint32_t type, std::span<const std::byte> payload) {
  if (type != kInsertRecord) return 0;
  zmq::message_t frame(payload.data(), payload.size());
  bus::InboundMessage message(std::move(frame));
  uint64_t count = 0;
  bus::decode([&] {
    auto request = message.root<proto::ReplayRequest>();
    if (request.isInsert()) count = request.getInsert().getCount();
  });
  return count;
}

}  // namespace

ShardDurability::ShardDurability(const DurabilityOptions& o, Table& table, RateLimiter& limiter,
                                 DeliveryStreams& streams, const Redo& redo)
    : options_(o), table_(table), limiter_(limiter), streams_(streams), last_snapshot_(now_seconds()) {
  check_or_write_settings(o.data_dir, settings_text(table_, o.selector));
  const RecoveryStats r = Journal::recover(
      o.data_dir,
      [&](SnapshotSource& source) { read_shard_snapshot(source, table_, limiter_, streams_, o.data_dir); },
      [&](uint32_t type, std::span<const std::byte> payload) { replay_record(type, payload, redo); },
      RecoveryOptions{o.accept_loss, transitions_in_record});
  report(r);
  if (const double forgotten = limiter_.forget_samples_beyond_inserts(); forgotten > 0) {
    // Only after a loss: the samples record outlived the inserts it counted on.
    spdlog::warn("shard {}: the rate limiter's samples ({}) were ahead of what its {} inserts allow; {} forgotten, so "
                 "the learner samples from what the shard holds instead of waiting for inserts that were lost",
                 o.shard_index, limiter_.samples() + forgotten, limiter_.inserts(), forgotten);
    journaled_samples_ = -1;  // the next commit journals the lowered count
  }
  journal_ = std::make_unique<Journal>(o.data_dir, o.sync);
}

void ShardDurability::report(const RecoveryStats& r) const {
  const int shard = options_.shard_index;
  if (!r.unmarked_snapshots.empty()) {
    spdlog::warn("shard {}: {} has no MANIFEST but snapshot files {} (all kept, none deleted): {}", shard,
                 options_.data_dir, fmt::join(r.unmarked_snapshots, ", "), r.unmarked_choice);
  }
  if (r.loss) {
    const JournalLoss& l = *r.loss;
    spdlog::error("shard {}: DATA LOST (--accept-loss): the journal was corrupt at byte offset {} of {} ({}); cut "
                  "there: {} valid records holding {} acknowledged transitions ({} bytes, {} later segments) were "
                  "dropped and kept as .lost files; the shard goes on with {} transitions",
                  shard, l.offset, l.segment, l.problem, l.records, l.transitions, l.bytes, l.later_segments,
                  table_.size());
  }
  if (r.snapshot_loaded || r.records > 0) {
    spdlog::info("shard {}: recovered {} transitions ({} inserted so far) from {}: snapshot {}, {} journal records{}",
                 shard, table_.size(), table_.inserts(), options_.data_dir, r.snapshot_loaded ? "yes" : "no",
                 r.records, r.truncated_bytes && !r.loss ? fmt::format(", {} torn bytes cut", r.truncated_bytes) : "");
  }
}

void ShardDurability::record_insert(std::span<const std::byte> request) { journal_->append(kInsertRecord, request); }

void ShardDurability::record_priorities(std::span<const std::byte> request) {
  journal_->append(kPrioritiesRecord, request);
}

void ShardDurability::record_hello(std::span<const std::byte> request) {
  journal_->append(kHelloRecord, request);
  journal_->commit();
}

void ShardDurability::commit() {
  if (limiter_.samples() != journaled_samples_) {
    journaled_samples_ = limiter_.samples();
    journal_->append(kSamplesRecord, std::as_bytes(std::span(&journaled_samples_, 1)));
  }
  journal_->commit();
}

void ShardDurability::maybe_snapshot() {
  if (journal_->poll_snapshot()) ++snapshots_;
  // Every snapshot_every_s, or sooner once the journal since the last snapshot has grown to
  // twice the table: that bounds both the disk a shard uses and its recovery time.
  const bool due = now_seconds() - last_snapshot_ >= options_.snapshot_every_s ||
                   journal_->bytes_written() - journal_bytes_at_snapshot_ > 2 * table_.memory_bytes();
  if (journal_->snapshot_in_flight() || !due) return;
  journal_bytes_at_snapshot_ = journal_->bytes_written();
  const double start = now_seconds();
  const uint64_t segment = journal_->rotate();
  journal_->start_snapshot(segment, [this](SnapshotSink& sink) { write_state(sink); });
  last_snapshot_ = now_seconds();
  max_snapshot_pause_s_ = std::max(max_snapshot_pause_s_, last_snapshot_ - start);
}

void ShardDurability::final_snapshot() {
  if (journal_->poll_snapshot()) ++snapshots_;
  const uint64_t segment = journal_->rotate();
  journal_->snapshot_now(segment, [this](SnapshotSink& sink) { write_state(sink); });
  ++snapshots_;
}

void ShardDurability::write_state(SnapshotSink& sink) const { write_shard_snapshot(sink, table_, limiter_, streams_); }

void ShardDurability::replay_record(uint32_t type, std::span<const std::byte> payload, const Redo& redo) {
  if (type == kSamplesRecord) {
    double samples;
    if (payload.size() != sizeof samples) throw std::runtime_error("journal samples record of the wrong size");
    std::memcpy(&samples, payload.data(), sizeof samples);
    limiter_.restore(limiter_.inserts(), samples);
    journaled_samples_ = samples;
    return;
  }
  zmq::message_t frame(payload.data(), payload.size());
  bus::InboundMessage message(std::move(frame));
  bus::decode([&] {
    auto request = message.root<proto::ReplayRequest>();
    if (type == kInsertRecord && request.isInsert()) {
      auto batch = request.getInsert();
      if (streams_.stored_before(batch.getActorId(), batch.getSequence())) return;  // already in the snapshot
      redo.store(batch);
    } else if (type == kHelloRecord && request.isHello()) {
      (void)streams_.hello(request.getHello().getActorId(), request.getHello().getWriterIncarnation());
    } else if (type == kPrioritiesRecord && request.isUpdatePriorities()) {
      redo.apply_priorities(request.getUpdatePriorities());
    } else {
      throw bus::BadMessage("journal record of type " + std::to_string(type) + " holds another request");
    }
  });
}

}  // namespace polyak::replay
