#include "replay/table.h"

#include <algorithm>
#include <stdexcept>
#include <string>

namespace polyak::replay {

Table::Table(int64_t capacity, int obs_dim, int action_dim)
    : capacity_(capacity), obs_dim_(obs_dim), action_dim_(action_dim) {
  if (capacity <= 0 || obs_dim <= 0 || action_dim <= 0) {
    throw std::invalid_argument("replay table needs capacity, obs_dim and action_dim > 0; got " +
                                std::to_string(capacity) + ", " + std::to_string(obs_dim) + ", " +
                                std::to_string(action_dim));
  }
  const auto n = static_cast<size_t>(capacity);
  obs_.resize(n * obs_dim);
  next_obs_.resize(n * obs_dim);
  actions_.resize(n * action_dim);
  rewards_.resize(n);
  discounts_.resize(n);
  terminated_.resize(n);
  truncated_.resize(n);
}

size_t Table::memory_bytes() const {
  return (obs_.size() + next_obs_.size() + actions_.size() + rewards_.size() + discounts_.size()) *
             sizeof(float) +
         terminated_.size() + truncated_.size();
}

void Table::insert(const TransitionView& t) {
  const int64_t s = next_;
  std::copy(t.observation.begin(), t.observation.end(), &obs_[s * obs_dim_]);
  std::copy(t.next_observation.begin(), t.next_observation.end(), &next_obs_[s * obs_dim_]);
  std::copy(t.action.begin(), t.action.end(), &actions_[s * action_dim_]);
  rewards_[s] = t.reward;
  discounts_[s] = t.discount;
  terminated_[s] = t.terminated;
  truncated_[s] = t.truncated;
  next_ = (next_ + 1) % capacity_;
  size_ = std::min(size_ + 1, capacity_);
  ++inserts_;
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

void Table::sample_uniform(Rng& rng, std::span<int64_t> slots) const {
  // Every stored transition occupies one of the physical slots [0, size_): before the ring
  // wraps they are the first size_ slots, after it all capacity_ slots are full.
  for (auto& s : slots) s = static_cast<int64_t>(rng.below(static_cast<uint64_t>(size_)));
}

}  // namespace polyak::replay
