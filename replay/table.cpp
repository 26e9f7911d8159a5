#include "replay/table.h"

#include <fmt/format.h>

#include <algorithm>
#include <new>
#include <stdexcept>
#include <string>

#include "replay/checkpointing/snapshot.h"

namespace polyak::replay {
namespace {

// A bare "std::bad_alloc" would not say that the capacity is what to change.
std::runtime_error allocation_error(int64_t capacity, int obs_dim, int action_dim) {
  const uint64_t bytes = Table::storage_bytes(capacity, obs_dim, action_dim);
  return std::runtime_error(fmt::format(
      "cannot allocate the replay table: {} transitions of {} observation and {} action floats need {} bytes "
      "({:.1f} GiB), more than this process can get; lower replay.capacity (or add shards on other machines)",
      capacity, obs_dim, action_dim, bytes, double(bytes) / double(uint64_t(1) << 30)));
}

}  // namespace

Table::Table(int64_t capacity, int obs_dim, int action_dim, std::unique_ptr<Selector> selector)
    : capacity_(capacity), obs_dim_(obs_dim), action_dim_(action_dim), selector_(std::move(selector)) {
  if (capacity <= 0 || obs_dim <= 0 || action_dim <= 0) {
    throw std::invalid_argument("replay table needs capacity, obs_dim and action_dim > 0; got " +
                                std::to_string(capacity) + ", " + std::to_string(obs_dim) + ", " +
                                std::to_string(action_dim));
  }
  const auto n = static_cast<size_t>(capacity);
  try {
    if (!selector_) selector_ = make_uniform_selector(capacity);
    obs_.resize(n * obs_dim);
    next_obs_.resize(n * obs_dim);
    actions_.resize(n * action_dim);
    rewards_.resize(n);
    discounts_.resize(n);
    terminated_.resize(n);
    truncated_.resize(n);
    keys_.resize(n);
    origins_.resize(n);
  } catch (const std::bad_alloc&) {
    throw allocation_error(capacity, obs_dim, action_dim);
  } catch (const std::length_error&) {  // past the vector's max_size
    throw allocation_error(capacity, obs_dim, action_dim);
  }
}

uint64_t Table::storage_bytes(int64_t capacity, int obs_dim, int action_dim) {
  // obs and next_obs, actions, reward and discount floats; two flag bytes; key and origin.
  const uint64_t per_transition = (2 * uint64_t(obs_dim) + uint64_t(action_dim) + 2) * sizeof(float) +
                                  2 * sizeof(uint8_t) + 2 * sizeof(uint64_t);
  return uint64_t(capacity) * per_transition;
}

size_t Table::memory_bytes() const {
  return (obs_.size() + next_obs_.size() + actions_.size() + rewards_.size() + discounts_.size()) *
             sizeof(float) +
         terminated_.size() + truncated_.size() + (keys_.size() + origins_.size()) * sizeof(uint64_t) +
         selector_->memory_bytes();
}

uint64_t Table::insert(const TransitionView& t, uint64_t origin) {
  const int64_t s = next_;
  std::copy(t.observation.begin(), t.observation.end(), &obs_[s * obs_dim_]);
  std::copy(t.next_observation.begin(), t.next_observation.end(), &next_obs_[s * obs_dim_]);
  std::copy(t.action.begin(), t.action.end(), &actions_[s * action_dim_]);
  rewards_[s] = t.reward;
  discounts_[s] = t.discount;
  terminated_[s] = t.terminated;
  truncated_[s] = t.truncated;
  const auto key = uint64_t(inserts_);
  keys_[s] = key;
  origins_[s] = origin;
  selector_->insert(s);
  next_ = (next_ + 1) % capacity_;
  size_ = std::min(size_ + 1, capacity_);
  ++inserts_;
  return key;
}

TransitionView Table::at(int64_t index) const {
  if (index < 0 || index >= size_) {
    throw std::out_of_range("replay index " + std::to_string(index) + " outside [0, " + std::to_string(size_) + ")");
  }
  const int64_t oldest = size_ < capacity_ ? 0 : next_;
  const int64_t s = (oldest + index) % capacity_;
  return {observation(s), action(s), rewards_[s], discounts_[s], next_observation(s),
          terminated_[s] != 0, truncated_[s] != 0};
}

void Table::sample(Rng& rng, std::span<int64_t> slots, std::span<double> probabilities) {
  // Every stored transition occupies one of the physical slots [0, size_): before the ring
  // wraps they are the first size_ slots, after it all capacity_ slots are full.
  selector_->sample(rng, size_, slots, probabilities);
}

int64_t Table::slot_of(uint64_t key) const {
  // Stored keys are the last size_ insert indices: [inserts - size, inserts).
  if (key >= uint64_t(inserts_) || key < uint64_t(inserts_ - size_)) return -1;
  return int64_t(key % uint64_t(capacity_));
}

void Table::restore_position(const Position& p) {
  const bool full_ring = p.size == capacity_ && p.inserts >= capacity_;
  const bool filling = p.size < capacity_ && p.inserts == p.size && p.next == p.size;
  if (p.size < 0 || p.size > capacity_ || p.next < 0 || p.next >= capacity_ || p.inserts < p.size ||
      !(full_ring || filling) || (full_ring && p.next != p.inserts % capacity_)) {
    throw std::invalid_argument("snapshot position (size " + std::to_string(p.size) + ", next " +
                                std::to_string(p.next) + ", inserts " + std::to_string(p.inserts) +
                                ") does not fit a table of capacity " + std::to_string(capacity_));
  }
  size_ = p.size;
  next_ = p.next;
  inserts_ = p.inserts;
}

namespace {

const char* selector_kind_name(bool prioritized) { return prioritized ? "prioritized" : "uniform"; }

}  // namespace

template <class Self, class F>
void Table::for_each_region(Self& t, F&& f) {
  const size_t n = size_t(t.size_);
  f(std::span(t.obs_).first(n * t.obs_dim_));
  f(std::span(t.next_obs_).first(n * t.obs_dim_));
  f(std::span(t.actions_).first(n * t.action_dim_));
  f(std::span(t.rewards_).first(n));
  f(std::span(t.discounts_).first(n));
  f(std::span(t.terminated_).first(n));
  f(std::span(t.truncated_).first(n));
  f(std::span(t.keys_).first(n));
  f(std::span(t.origins_).first(n));
}

Table::SnapshotShape Table::snapshot_shape() const {
  return {selector_->prioritized(), capacity_, obs_dim_, action_dim_, position(), selector_->max_priority()};
}

void Table::save(SnapshotSink& sink) const {
  for_each_region(*this, [&](auto region) { sink.write(std::as_bytes(region)); });
  if (!selector_->prioritized()) return;
  for (int64_t slot = 0; slot < size_; ++slot) sink.write_value(selector_->priority(slot));
}

void Table::check_shape(const SnapshotShape& shape) const {
  const bool prioritized = selector_->prioritized();
  if (shape.capacity != capacity_ || shape.obs_dim != obs_dim_ || shape.action_dim != action_dim_ ||
      shape.prioritized != prioritized) {
    throw std::runtime_error(fmt::format(
        "holds capacity {}, dims {}+{}, {} selector; this shard is configured with capacity {}, dims {}+{}, {} selector",
        shape.capacity, shape.obs_dim, shape.action_dim, selector_kind_name(shape.prioritized), capacity_, obs_dim_,
        action_dim_, selector_kind_name(prioritized)));
  }
}

void Table::restore(SnapshotSource& source, const SnapshotShape& shape) {
  check_shape(shape);
  const bool prioritized = selector_->prioritized();
  restore_position(shape.position);
  for_each_region(*this, [&](auto region) { source.read(std::as_writable_bytes(region)); });
  for (int64_t slot = 0; slot < size_; ++slot) {
    selector_->insert(slot);
    if (prioritized) selector_->set_priority(slot, source.read_value<double>());  // throws for corrupt values
  }
  if (prioritized) selector_->set_max_priority(shape.max_priority);
}

}  // namespace polyak::replay
