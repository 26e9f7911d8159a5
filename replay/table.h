// Fixed-capacity FIFO storage of transitions, structure of arrays.
//
// Inserting past capacity overwrites the oldest transitions. Memory is allocated once, at
// construction; insert and sample allocate nothing. Not thread-safe: the shard server's
// single event loop owns it.
#pragma once

#include <cstdint>
#include <span>
#include <vector>

#include "common/rng.h"

namespace polyak::replay {

// One transition's fields, as views into caller memory (obs_dim / action_dim floats).
struct TransitionView {
  std::span<const float> observation;
  std::span<const float> action;
  float reward;
  float discount;
  std::span<const float> next_observation;
  bool terminated;
  bool truncated;
};

class Table {
 public:
  Table(int64_t capacity, int obs_dim, int action_dim);
  Table(const Table&) = delete;
  Table& operator=(const Table&) = delete;

  int obs_dim() const { return obs_dim_; }
  int action_dim() const { return action_dim_; }
  int64_t capacity() const { return capacity_; }
  int64_t size() const { return size_; }
  int64_t inserts() const { return inserts_; }  // transitions inserted since construction
  size_t memory_bytes() const;

  // Appends one transition (evicting the oldest at capacity).
  void insert(const TransitionView& t);

  // Index (0 = oldest stored) -> the stored transition.
  TransitionView at(int64_t index) const;

  // Draws `count` slots uniformly with replacement into `slots` (size >= count).
  // Requires size() > 0.
  void sample_uniform(Rng& rng, std::span<int64_t> slots) const;

  // Views of a physical slot (what sample_uniform returns).
  std::span<const float> observation(int64_t slot) const { return {&obs_[slot * obs_dim_], size_t(obs_dim_)}; }
  std::span<const float> next_observation(int64_t slot) const { return {&next_obs_[slot * obs_dim_], size_t(obs_dim_)}; }
  std::span<const float> action(int64_t slot) const { return {&actions_[slot * action_dim_], size_t(action_dim_)}; }
  float reward(int64_t slot) const { return rewards_[slot]; }
  float discount(int64_t slot) const { return discounts_[slot]; }
  bool terminated(int64_t slot) const { return terminated_[slot]; }
  bool truncated(int64_t slot) const { return truncated_[slot]; }

 private:
  int64_t capacity_;
  int obs_dim_;
  int action_dim_;
  int64_t size_ = 0;
  int64_t next_ = 0;  // physical slot the next insert writes
  int64_t inserts_ = 0;
  std::vector<float> obs_, actions_, rewards_, discounts_, next_obs_;
  std::vector<uint8_t> terminated_, truncated_;
};

}  // namespace polyak::replay
