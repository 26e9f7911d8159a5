// Fixed-capacity FIFO storage of transitions, structure of arrays.
//
// Inserting past capacity overwrites the oldest transitions. Every insert gets a key, the
// table's running insert index: it names the item for priority updates and turns stale
// (slot_of() == -1) once the item is evicted.
//
// Image tables (FrameLayout::images()) keep each frame once, in a ring of frame_capacity
// frames: an insert message's distinct frames go in first (add_frames), then its
// transitions, which name their observations' frames by index into them. A message's
// frames stay while any of its transitions does; when the ring has no room for a new
// message's frames, the oldest transitions are evicted before capacity is reached, so the
// table holds fewer transitions than its capacity when they use more frames than the ring
// was sized for (about 1 + (stack + n) / send_batch frames a transition in a run). Which stored items a sample draws is the
// selector's business (replay/selectors/): the table tells it about every insert.
// Memory is allocated once, at construction; insert and sample allocate nothing.
// Not thread-safe: the shard server's single event loop owns it.
#pragma once

#include <cstddef>
#include <cstdint>
#include <memory>
#include <span>
#include <vector>

#include "common/rng.h"
#include "replay/selectors/selector.h"
#include "replay/transition.h"

namespace polyak::replay {

class SnapshotSink;    // replay/checkpointing/snapshot.h
class SnapshotSource;

// Where a stored transition came from: the actor and the sequence number of its insert
// batch. Packed into one word (actor ids below 2^24, sequences below 2^40).
inline uint64_t pack_origin(uint32_t actor, uint64_t sequence) { return (uint64_t(actor) << 40) | sequence; }
inline uint32_t origin_actor(uint64_t origin) { return uint32_t(origin >> 40); }
inline uint64_t origin_sequence(uint64_t origin) { return origin & ((uint64_t(1) << 40) - 1); }

class Table {
 public:
  // `selector` null: uniform. Allocates (and zero-fills) all of its storage at once:
  // throws std::invalid_argument for non-positive sizes, std::runtime_error naming the
  // bytes (storage_bytes) when they cannot be allocated.
  // Image tables: `frames` gives the layout, obs_dim must be frames.stack * frames.frame_bytes
  // and frames.frame_capacity at least 1 (std::invalid_argument otherwise).
  Table(int64_t capacity, int obs_dim, int action_dim, std::unique_ptr<Selector> selector = nullptr,
        FrameLayout frames = {});
  // The bytes a table of this shape allocates for its transitions and frames (not its selector).
  static uint64_t storage_bytes(int64_t capacity, int obs_dim, int action_dim, FrameLayout frames = {});
  Table(const Table&) = delete;
  Table& operator=(const Table&) = delete;

  int obs_dim() const { return obs_dim_; }
  int action_dim() const { return action_dim_; }
  int64_t capacity() const { return capacity_; }
  int64_t size() const { return size_; }
  int64_t inserts() const { return inserts_; }  // transitions inserted since creation
  size_t memory_bytes() const;
  const FrameLayout& frame_layout() const { return frames_; }

  // Appends one transition (evicting the oldest at capacity); returns its key. Image
  // tables: its frame indices refer to the frames of the last add_frames (std::out_of_range
  // for one past them, storing nothing).
  uint64_t insert(const TransitionView& t, uint64_t origin = 0);

  // Image tables: stores an insert message's frames (a whole number of frames), first
  // evicting the oldest transitions while the frames still in use leave too little room;
  // returns how many there were. Throws std::invalid_argument (storing nothing) for a
  // partial frame, none, or more than frame_capacity, and std::logic_error for a float table.
  int64_t add_frames(std::span<const uint8_t> frames);
  // Image tables: the frames stored since creation, and the id of frame `j` of a slot's
  // observation (or next observation) stack; frame(id) is its bytes while stored.
  uint64_t frames_inserted() const { return frames_inserted_; }
  uint64_t frame_id(int64_t slot, bool next, int j) const {
    return frame_base_[slot] + frame_index_[(slot * 2 + (next ? 1 : 0)) * frames_.stack + j];
  }
  std::span<const uint8_t> frame(uint64_t id) const {
    return {&frame_bytes_[(id % uint64_t(frames_.frame_capacity)) * frames_.frame_bytes], size_t(frames_.frame_bytes)};
  }
  // Frames that stored transitions may use: those of their insert messages.
  uint64_t frames_in_use() const {
    return !frames_.images() || size_ == 0 ? 0 : frames_inserted_ - frame_base_[oldest_slot()];
  }

  // Index (0 = oldest stored) -> the stored transition (float tables; an image table's
  // has empty observations).
  TransitionView at(int64_t index) const;

  // Draws slots.size() slots with replacement, as the selector decides, and each draw's
  // probability. Requires size() > 0.
  void sample(Rng& rng, std::span<int64_t> slots, std::span<double> probabilities);

  // The physical slot holding the item with this key, or -1 if it was evicted (or never
  // inserted).
  int64_t slot_of(uint64_t key) const;

  Selector& selector() { return *selector_; }
  const Selector& selector() const { return *selector_; }

  // Views of a physical slot (what sample returns).
  std::span<const float> observation(int64_t slot) const { return {&obs_[slot * obs_dim_], size_t(obs_dim_)}; }
  std::span<const float> next_observation(int64_t slot) const { return {&next_obs_[slot * obs_dim_], size_t(obs_dim_)}; }
  std::span<const float> action(int64_t slot) const { return {&actions_[slot * action_dim_], size_t(action_dim_)}; }
  float reward(int64_t slot) const { return rewards_[slot]; }
  float discount(int64_t slot) const { return discounts_[slot]; }
  bool terminated(int64_t slot) const { return terminated_[slot]; }
  bool truncated(int64_t slot) const { return truncated_[slot]; }
  uint64_t key(int64_t slot) const { return keys_[slot]; }
  uint64_t origin(int64_t slot) const { return origins_[slot]; }

  // Snapshots. The ring's position (size may be below capacity with a wrapped ring when an
  // image table evicted early; frames: the frames inserted, 0 for a float table).
  struct Position {
    int64_t size = 0, next = 0, inserts = 0;
    uint64_t frames = 0;
  };
  Position position() const { return {size_, next_, inserts_, frames_inserted_}; }
  // Throws std::invalid_argument if the position does not fit this table.
  void restore_position(const Position& p);

  // What a snapshot says about the table before its section: its shape, its ring position
  // and the selector's max priority. (The shard's snapshot header holds it, among the
  // other components' fields: replay/shard_snapshot.h.)
  struct SnapshotShape {
    bool prioritized = false;
    int64_t capacity = 0;
    int obs_dim = 0;
    int action_dim = 0;
    Position position;
    double max_priority = 1;
    FrameLayout frames;
  };
  SnapshotShape snapshot_shape() const;
  // Throws std::runtime_error, naming both, when a snapshot of `shape` cannot be restored
  // into this table (other capacity, dims or kind of selector).
  void check_shape(const SnapshotShape& shape) const;
  // The table's section: the stored slots of every array, in physical slot order, as byte
  // regions in a fixed order (observations, next observations, actions, rewards, discounts,
  // terminated, truncated, keys, origins; image tables: frame bases and indices instead of
  // observations, at the end), then the frames in use, oldest first, then, for a
  // prioritized selector, each stored slot's priority (f64), in the same order. Runs in the snapshot child: allocates nothing, takes no lock; throws
  // what the sink throws.
  void save(SnapshotSink& sink) const;
  // Reads the section save() wrote for a table of `shape` (from the snapshot header) into
  // this table, and gives the selector every stored slot with its priority. Throws
  // std::runtime_error when `shape` does not fit this table (naming both),
  // std::invalid_argument for a corrupt position or priority, and what the source throws.
  void restore(SnapshotSource& source, const SnapshotShape& shape);

 private:
  // Calls f with each array's stored part, in the snapshot's order (const or not).
  template <class Self, class F>
  static void for_each_region(Self& self, F&& f);
  // Calls f(first, count) with the stored slots as at most two runs of physical slots, in slot order.
  template <class F>
  void for_each_run(F&& f) const;
  int64_t oldest_slot() const { return (next_ - size_ + capacity_) % capacity_; }
  void evict_oldest();
  // Calls f with the frames in use as at most two byte runs of the ring, oldest first.
  template <class Self, class F>
  static void for_each_frame_run(Self& self, F&& f);
  // Restore's checks of the frames named by the stored slots (std::invalid_argument).
  void check_frame_references() const;

  int64_t capacity_;
  int obs_dim_;
  int action_dim_;
  FrameLayout frames_;
  int64_t size_ = 0;
  int64_t next_ = 0;  // physical slot the next insert writes
  int64_t inserts_ = 0;
  std::vector<float> obs_, actions_, rewards_, discounts_, next_obs_;
  std::vector<uint8_t> terminated_, truncated_;
  std::vector<uint64_t> keys_, origins_;
  // Image tables: the frame ring, each slot's message's first frame id and its 2 * stack
  // indices from there (observation stack, then next observation stack).
  std::vector<uint8_t> frame_bytes_;
  std::vector<uint64_t> frame_base_;
  std::vector<uint32_t> frame_index_;
  uint64_t frames_inserted_ = 0;
  uint64_t message_base_ = 0;    // id of the last add_frames' first frame
  uint32_t message_frames_ = 0;  // and how many it stored
  std::unique_ptr<Selector> selector_;
};

}  // namespace polyak::replay
