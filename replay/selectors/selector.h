// Selectors: the policies a replay table consults to choose which stored transitions a
// sample draws (Reverb's selectors/interface.h). The table owns the transitions; a selector
// keeps only per-slot bookkeeping (priorities, a sum tree) and is told about every write.
// Not thread-safe, like the table: only the table's owner (the shard's event loop) calls it.
//
// Slots are the table's physical slots [0, capacity). The table's ring fills them in order
// and, once full, overwrites the oldest; an image table may also evict its oldest early (to
// make room for frames), so the stored ones are a ring range [oldest, oldest + size).
#pragma once

#include <cmath>
#include <cstddef>
#include <cstdint>
#include <memory>
#include <span>
#include <sstream>
#include <stdexcept>
#include <string>
#include <string_view>

#include "common/config_enums.h"
#include "common/rng.h"

namespace polyak::replay {

// Chooses which stored transitions a sample draws. Slots are the table's physical slots
// [0, capacity).
class Selector {
 public:
  virtual ~Selector() = default;

  // A transition was written into `slot` (new, or overwriting the evicted oldest). Its
  // priority becomes max_priority(). Throws std::out_of_range for a slot outside
  // [0, capacity).
  virtual void insert(int64_t slot) = 0;

  // The transition in `slot` was evicted and nothing replaces it yet: it is drawn no more
  // (prioritized: its weight becomes 0). Throws std::out_of_range like insert.
  virtual void erase(int64_t slot) = 0;

  // Draws slots.size() slots with replacement among the `size` stored ones, the ring range
  // [oldest, oldest + size) modulo capacity, and writes each draw's selection probability
  // into probabilities[i] (same length). Requires size > 0 and every slot of the range
  // inserted (and not erased). Allocates nothing: it runs once per learner batch.
  virtual void sample(Rng& rng, int64_t oldest, int64_t size, std::span<int64_t> slots,
                      std::span<double> probabilities) = 0;

  // Sum of the selection weights of the `size` stored slots: size for uniform, the sum
  // tree's total for prioritized. A draw picks slot i with probability weight(i) / mass(size).
  virtual double mass(int64_t size) const = 0;
  // The smallest selection weight among the `size` stored slots (uniform: 1; prioritized:
  // the sum tree's smallest positive leaf), so min_weight / mass is the chance of the least
  // likely stored slot. Requires size > 0.
  virtual double min_weight(int64_t size) const = 0;

  // Whether priorities mean anything (false for uniform).
  virtual bool prioritized() const = 0;

  // Sets a slot's priority. Throws std::invalid_argument naming the value if it is NaN,
  // infinite or negative, and std::out_of_range for a slot that holds no transition; in
  // both cases nothing changes. Uniform: validates and ignores.
  virtual void set_priority(int64_t slot, double priority) = 0;

  // The slot's raw priority as last set (uniform: 1). For snapshots.
  virtual double priority(int64_t slot) const = 0;

  // Priority given to new items (prioritized: the largest priority ever set, initially 1;
  // uniform: 1). Settable for restoring snapshots; set_max_priority validates like
  // set_priority (uniform: validates and ignores).
  virtual double max_priority() const = 0;
  virtual void set_max_priority(double p) = 0;

  // Heap and object bytes held, fixed at construction.
  virtual size_t memory_bytes() const = 0;
};

// Throws std::out_of_range naming the slot unless it is one of [0, capacity).
inline void check_slot(int64_t slot, int64_t capacity) {
  if (slot >= 0 && slot < capacity) return;
  throw std::out_of_range("selector slot " + std::to_string(slot) + " outside [0, " + std::to_string(capacity) + ")");
}

// Throws std::invalid_argument naming `value` unless it is a finite number >= 0. `what`
// says whose it is ("priority", "max priority"), `slot` which slot's (-1: none). Builds
// the message only on failure, so the valid path allocates nothing.
inline void check_priority(double value, const char* what, int64_t slot = -1) {
  if (std::isfinite(value) && value >= 0.0) return;
  std::ostringstream os;
  os << what;
  if (slot >= 0) os << " for slot " << slot;
  os << " is " << value << "; a priority must be a finite number >= 0";
  throw std::invalid_argument(os.str());
}

// Every stored slot equally likely. Throws std::invalid_argument for capacity < 1.
std::unique_ptr<Selector> make_uniform_selector(int64_t capacity);

// Proportional prioritized replay (Schaul et al. 2016): slot i is drawn with probability
// max(p_i, 1e-6)^priority_exponent / sum. Throws std::invalid_argument for capacity < 1 or
// unless the exponent is finite and >= 0 (and small enough that the 1e-6 floor's weight
// stays a normal double, exponent <= ~51; see prioritized.h).
std::unique_ptr<Selector> make_prioritized_selector(int64_t capacity, double priority_exponent);

// The selector of kind `kind` (replay.selector, common/config_enums.h); priority_exponent is alpha, used by the prioritized selector only.
std::unique_ptr<Selector> make_selector(SelectorKind kind, int64_t capacity, double priority_exponent);

}  // namespace polyak::replay
