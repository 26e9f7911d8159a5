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
std::runtime_error allocation_error(int64_t capacity, int obs_dim, int action_dim, const FrameLayout& frames) {
  const uint64_t bytes = Table::storage_bytes(capacity, obs_dim, action_dim, frames);
  const std::string what = frames.images() ? fmt::format("{} frames of {} bytes", frames.frame_capacity, frames.frame_bytes)
                                           : fmt::format("{} observation", obs_dim);
  return std::runtime_error(fmt::format(
      "cannot allocate the replay table: {} transitions of {} and {} action floats need {} bytes ({:.1f} GiB), more "
      "than this process can get; lower replay.capacity (or add shards on other machines)",
      capacity, what, action_dim, bytes, double(bytes) / double(uint64_t(1) << 30)));
}

void check_dimensions(int64_t capacity, int obs_dim, int action_dim, const FrameLayout& frames) {
  if (capacity <= 0 || obs_dim <= 0 || action_dim <= 0) {
    throw std::invalid_argument(fmt::format("replay table needs capacity, obs_dim and action_dim > 0; got {}, {}, {}",
                                            capacity, obs_dim, action_dim));
  }
  if (frames.images() && (frames.stack < 1 || int64_t(frames.stack) * frames.frame_bytes != obs_dim ||
                          frames.frame_capacity < 1)) {
    throw std::invalid_argument(fmt::format(
        "image replay table needs stack >= 1 frames of {} bytes making its {} observation values, and a frame "
        "capacity >= 1; got stack {}, frame capacity {}",
        frames.frame_bytes, obs_dim, frames.stack, frames.frame_capacity));
  }
}

}  // namespace

Table::Table(int64_t capacity, int obs_dim, int action_dim, std::unique_ptr<Selector> selector, FrameLayout frames)
    : capacity_(capacity), obs_dim_(obs_dim), action_dim_(action_dim), frames_(frames), selector_(std::move(selector)) {
  check_dimensions(capacity, obs_dim, action_dim, frames);
  const auto n = static_cast<size_t>(capacity);
  try {
    if (!selector_) selector_ = make_uniform_selector(capacity);
    if (frames.images()) {
      frame_bytes_.resize(size_t(frames.frame_capacity) * size_t(frames.frame_bytes));
      frame_base_.resize(n);
      frame_index_.resize(n * 2 * size_t(frames.stack));
    } else {
      obs_.resize(n * obs_dim);
      next_obs_.resize(n * obs_dim);
    }
    actions_.resize(n * action_dim);
    rewards_.resize(n);
    discounts_.resize(n);
    terminated_.resize(n);
    truncated_.resize(n);
    keys_.resize(n);
    origins_.resize(n);
  } catch (const std::bad_alloc&) {
    throw allocation_error(capacity, obs_dim, action_dim, frames);
  } catch (const std::length_error&) {  // past the vector's max_size
    throw allocation_error(capacity, obs_dim, action_dim, frames);
  }
}

uint64_t Table::storage_bytes(int64_t capacity, int obs_dim, int action_dim, FrameLayout frames) {
  // Actions, reward and discount floats; two flag bytes; key and origin; then the
  // observations: obs and next_obs floats, or a frame base and 2 * stack indices.
  uint64_t per_transition = (uint64_t(action_dim) + 2) * sizeof(float) + 2 * sizeof(uint8_t) + 2 * sizeof(uint64_t);
  if (!frames.images()) return uint64_t(capacity) * (per_transition + 2 * uint64_t(obs_dim) * sizeof(float));
  per_transition += sizeof(uint64_t) + 2 * uint64_t(frames.stack) * sizeof(uint32_t);
  return uint64_t(capacity) * per_transition + uint64_t(frames.frame_capacity) * uint64_t(frames.frame_bytes);
}

size_t Table::memory_bytes() const {
  return (obs_.size() + next_obs_.size() + actions_.size() + rewards_.size() + discounts_.size()) *
             sizeof(float) +
         terminated_.size() + truncated_.size() + (keys_.size() + origins_.size()) * sizeof(uint64_t) +
         frame_bytes_.size() + frame_base_.size() * sizeof(uint64_t) + frame_index_.size() * sizeof(uint32_t) +
         selector_->memory_bytes();
}

void Table::evict_oldest() {
  selector_->erase(oldest_slot());
  --size_;
}

int64_t Table::add_frames(std::span<const uint8_t> frames) {
  if (!frames_.images()) throw std::logic_error("add_frames on a replay table of float observations");
  const auto frame_bytes = size_t(frames_.frame_bytes);
  const auto count = int64_t(frames.size() / frame_bytes);
  if (frames.empty() || frames.size() % frame_bytes != 0 || count > frames_.frame_capacity) {
    throw std::invalid_argument(fmt::format(
        "an insert message's frames are {} bytes; they must be 1 to {} whole frames of {} bytes", frames.size(),
        frames_.frame_capacity, frame_bytes));
  }
  while (frames_in_use() + uint64_t(count) > uint64_t(frames_.frame_capacity)) evict_oldest();
  for (int64_t i = 0; i < count; ++i) {
    const uint64_t id = frames_inserted_ + uint64_t(i);
    std::copy_n(&frames[size_t(i) * frame_bytes], frame_bytes,
                &frame_bytes_[(id % uint64_t(frames_.frame_capacity)) * frame_bytes]);
  }
  message_base_ = frames_inserted_;
  message_frames_ = uint32_t(count);
  frames_inserted_ += uint64_t(count);
  return count;
}

uint64_t Table::insert(const TransitionView& t, uint64_t origin) {
  const int64_t s = next_;
  if (frames_.images()) {
    const auto stack = size_t(frames_.stack);
    for (const auto& indices : {t.observation_frames, t.next_observation_frames}) {
      if (indices.size() != stack || std::ranges::any_of(indices, [&](uint32_t i) { return i >= message_frames_; })) {
        throw std::out_of_range(fmt::format("an image transition names {} frames of the {} its message stored; "
                                            "it needs {} per observation, each below {}",
                                            indices.size(), message_frames_, stack, message_frames_));
      }
    }
    frame_base_[s] = message_base_;
    std::ranges::copy(t.observation_frames, &frame_index_[size_t(s) * 2 * stack]);
    std::ranges::copy(t.next_observation_frames, &frame_index_[(size_t(s) * 2 + 1) * stack]);
  } else {
    std::copy(t.observation.begin(), t.observation.end(), &obs_[s * obs_dim_]);
    std::copy(t.next_observation.begin(), t.next_observation.end(), &next_obs_[s * obs_dim_]);
  }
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
  const int64_t s = (oldest_slot() + index) % capacity_;
  if (frames_.images()) return {{}, action(s), rewards_[s], discounts_[s], {}, terminated_[s] != 0, truncated_[s] != 0};
  return {observation(s), action(s), rewards_[s], discounts_[s], next_observation(s),
          terminated_[s] != 0, truncated_[s] != 0};
}

void Table::sample(Rng& rng, std::span<int64_t> slots, std::span<double> probabilities) {
  selector_->sample(rng, oldest_slot(), size_, slots, probabilities);
}

int64_t Table::slot_of(uint64_t key) const {
  // Stored keys are the last size_ insert indices: [inserts - size, inserts).
  if (key >= uint64_t(inserts_) || key < uint64_t(inserts_ - size_)) return -1;
  return int64_t(key % uint64_t(capacity_));
}

void Table::restore_position(const Position& p) {
  // Keys are insert indices and slot = key % capacity, so next is fixed by inserts; the
  // stored ones are the last `size` (fewer than capacity when an image table evicted early).
  if (p.size < 0 || p.size > capacity_ || p.inserts < p.size || p.next < 0 || p.next >= capacity_ ||
      p.next != p.inserts % capacity_ ||
      // Only image tables evict before they are full; only they have frames.
      (!frames_.images() && (p.frames != 0 || (p.size < capacity_ && p.inserts != p.size)))) {
    throw std::invalid_argument(fmt::format(
        "snapshot position (size {}, next {}, inserts {}, frames {}) does not fit a table of capacity {}", p.size,
        p.next, p.inserts, p.frames, capacity_));
  }
  size_ = p.size;
  next_ = p.next;
  inserts_ = p.inserts;
  frames_inserted_ = p.frames;
  message_base_ = p.frames;
  message_frames_ = 0;
}

namespace {

const char* selector_kind_name(bool prioritized) { return prioritized ? "prioritized" : "uniform"; }

std::string describe_shape(int64_t capacity, int obs_dim, int action_dim, const FrameLayout& f, bool prioritized) {
  std::string images;
  if (f.images()) images = fmt::format(" (stacks of {} frames of {} bytes, {} frames)", f.stack, f.frame_bytes, f.frame_capacity);
  return fmt::format("capacity {}, dims {}{}+{}, {} selector", capacity, obs_dim, images, action_dim,
                     selector_kind_name(prioritized));
}

}  // namespace

template <class F>
void Table::for_each_run(F&& f) const {
  const int64_t oldest = oldest_slot();
  const int64_t first_run = std::min(size_, capacity_ - oldest);
  // In slot order: the wrapped part [0, size - first_run) first, then [oldest, ...).
  if (size_ > first_run) f(int64_t(0), size_ - first_run);
  if (first_run > 0) f(oldest, first_run);
}

template <class Self, class F>
void Table::for_each_region(Self& t, F&& f) {
  // Array by array, each as its stored runs (one run, [0, size), unless the ring wrapped).
  const auto region = [&](auto& array, size_t per_slot) {
    t.for_each_run([&](int64_t first, int64_t count) {
      f(std::span(array).subspan(size_t(first) * per_slot, size_t(count) * per_slot));
    });
  };
  if (!t.frames_.images()) {
    region(t.obs_, size_t(t.obs_dim_));
    region(t.next_obs_, size_t(t.obs_dim_));
  }
  region(t.actions_, size_t(t.action_dim_));
  region(t.rewards_, 1);
  region(t.discounts_, 1);
  region(t.terminated_, 1);
  region(t.truncated_, 1);
  region(t.keys_, 1);
  region(t.origins_, 1);
  if (t.frames_.images()) {
    region(t.frame_base_, 1);
    region(t.frame_index_, 2 * size_t(t.frames_.stack));
  }
}

template <class Self, class F>
void Table::for_each_frame_run(Self& t, F&& f) {
  const auto ring = uint64_t(t.frames_.frame_capacity), bytes = uint64_t(t.frames_.frame_bytes);
  const uint64_t in_use = t.frames_in_use(), first = (t.frames_inserted_ - in_use) % ring;
  const uint64_t first_run = std::min(in_use, ring - first);
  f(std::span(t.frame_bytes_).subspan(first * bytes, first_run * bytes));
  f(std::span(t.frame_bytes_).first((in_use - first_run) * bytes));
}

Table::SnapshotShape Table::snapshot_shape() const {
  return {selector_->prioritized(), capacity_, obs_dim_, action_dim_, position(), selector_->max_priority(), frames_};
}

void Table::save(SnapshotSink& sink) const {
  for_each_region(*this, [&](auto region) { sink.write(std::as_bytes(region)); });
  if (frames_.images()) for_each_frame_run(*this, [&](auto run) { sink.write(std::as_bytes(run)); });
  if (!selector_->prioritized()) return;
  for_each_run([&](int64_t first, int64_t count) {
    for (int64_t slot = first; slot < first + count; ++slot) sink.write_value(selector_->priority(slot));
  });
}

void Table::check_shape(const SnapshotShape& shape) const {
  const bool prioritized = selector_->prioritized();
  const FrameLayout& f = shape.frames;
  if (shape.capacity != capacity_ || shape.obs_dim != obs_dim_ || shape.action_dim != action_dim_ ||
      shape.prioritized != prioritized || f.frame_bytes != frames_.frame_bytes ||
      (f.images() && (f.stack != frames_.stack || f.frame_capacity != frames_.frame_capacity))) {
    throw std::runtime_error(fmt::format("holds {}; this shard is configured with {}",
                                         describe_shape(shape.capacity, shape.obs_dim, shape.action_dim, f, shape.prioritized),
                                         describe_shape(capacity_, obs_dim_, action_dim_, frames_, prioritized)));
  }
}

void Table::check_frame_references() const {
  // Bases rise with the keys, the oldest's are within the ring, and every frame named is
  // one of those stored: a corrupt section can name wrong frames but none outside the ring.
  const auto ring = uint64_t(frames_.frame_capacity);
  uint64_t previous = frames_inserted_ > ring ? frames_inserted_ - ring : 0;
  for (int64_t i = 0; i < size_; ++i) {
    const int64_t slot = (oldest_slot() + i) % capacity_;
    const uint64_t base = frame_base_[slot];
    bool fits = base >= previous && base < frames_inserted_;
    for (int j = 0; j < 2 * frames_.stack && fits; ++j) {
      fits = frame_index_[size_t(slot) * 2 * frames_.stack + j] < frames_inserted_ - base;
    }
    if (!fits) {
      throw std::invalid_argument(fmt::format("snapshot transition {} (key {}) names frames outside those stored", i, keys_[slot]));
    }
    previous = base;
  }
}

void Table::restore(SnapshotSource& source, const SnapshotShape& shape) {
  check_shape(shape);
  const bool prioritized = selector_->prioritized();
  restore_position(shape.position);
  for_each_region(*this, [&](auto region) { source.read(std::as_writable_bytes(region)); });
  if (frames_.images()) {
    check_frame_references();
    for_each_frame_run(*this, [&](auto run) { source.read(std::as_writable_bytes(run)); });
  }
  for_each_run([&](int64_t first, int64_t count) {
    for (int64_t slot = first; slot < first + count; ++slot) {
      selector_->insert(slot);
      if (prioritized) selector_->set_priority(slot, source.read_value<double>());  // throws for corrupt values
    }
  });
  if (prioritized) selector_->set_max_priority(shape.max_priority);
}

}  // namespace polyak::replay
