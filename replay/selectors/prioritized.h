// Proportional prioritized selection (Schaul, Quan, Antonoglou, Silver 2016, "Prioritized
// Experience Replay", ICLR: section 3.3, the proportional variant, and appendix B.2.1 for
// the sum tree). The same policy as Reverb's selectors/prioritized.h.
//
// Slot i is drawn with probability w_i / sum_k w_k, where w_i = max(p_i, 1e-6)^alpha and
// alpha is the priority exponent (0: uniform, 1: fully proportional). A priority of 0 would
// make an item unreachable; the 1e-6 floor plays the role of Schaul's epsilon in
// p_i = |delta_i| + epsilon. New items get max_priority(): the largest priority ever set,
// initially 1 (Schaul et al., Algorithm 1, lines 2 and 6), so a new transition is likely to
// be replayed soon, before its TD error is known.
//
// The weights live in a SumTree: insert, set_priority and each draw cost O(log capacity);
// nothing is allocated after construction. Limits checked where the values enter: an
// exponent whose floor weight 1e-6^alpha would not be a normal double (alpha > ~51) is
// refused at construction, and a priority whose weight exceeds DBL_MAX / (2 capacity) is
// refused by set_priority / set_max_priority, so the total stays finite and positive.
#pragma once

#include <vector>

#include "replay/selectors/selector.h"
#include "replay/selectors/sum_tree.h"

namespace polyak::replay {

class PrioritizedSelector final : public Selector {
 public:
  // The floor under every priority before the exponent is applied (see above).
  static constexpr double kPriorityFloor = 1e-6;

  // Throws std::invalid_argument for capacity < 1 or an exponent that is not finite, is
  // negative, or underflows the floor's weight.
  PrioritizedSelector(int64_t capacity, double priority_exponent);

  // The slot gets max_priority(). Throws std::out_of_range outside [0, capacity).
  void insert(int64_t slot) override;
  // Each draw: u = rng.uniform() * total, slot = the sum tree leaf containing u,
  // probability = w_slot / total. Allocates nothing.
  void erase(int64_t slot) override;
  void sample(Rng& rng, int64_t oldest, int64_t size, std::span<int64_t> slots,
              std::span<double> probabilities) override;
  // The sum tree's total; `size` is not needed, as unwritten slots weigh 0.
  double mass(int64_t size) const override { return tree_.total(); }
  // The sum tree's smallest positive leaf (every written slot weighs >= the floor's weight).
  double min_weight(int64_t size) const override { return tree_.min_positive(); }
  bool prioritized() const override { return true; }
  // Also raises max_priority() to `priority` if larger. Throws std::out_of_range for a
  // slot not yet inserted, std::invalid_argument for NaN, infinite or negative priorities
  // and for ones whose weight would overflow the total (see above); nothing changes then.
  void set_priority(int64_t slot, double priority) override;
  double priority(int64_t slot) const override;
  double max_priority() const override { return max_priority_; }
  // Sets the priority new items get, lower or higher (restoring a snapshot). Validates
  // like set_priority.
  void set_max_priority(double p) override;
  size_t memory_bytes() const override;

  double priority_exponent() const { return exponent_; }
  // w = max(p, 1e-6)^alpha.
  double weight(double priority) const;

 private:
  // check_priority, then the overflow limit.
  void check_weight(double priority, const char* what, int64_t slot) const;

  double exponent_;
  double weight_limit_;         // DBL_MAX / (2 capacity): capacity of these sum finitely
  double max_priority_ = 1.0;
  int64_t filled_ = 0;          // slots [0, filled_) have been written
  std::vector<double> priorities_;  // raw, as set; 0 for slots never written
  SumTree tree_;                // weights; 0 for slots never written
};

}  // namespace polyak::replay
