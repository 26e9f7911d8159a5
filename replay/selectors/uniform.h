// Uniform selection: every stored slot equally likely, priorities ignored (Reverb's
// selectors/uniform.h). One rng.below(size) per draw, as the table's own uniform sampling
// did before selectors, so switching to it changes no seeded run.
#pragma once

#include "replay/selectors/selector.h"

namespace polyak::replay {

class UniformSelector final : public Selector {
 public:
  // Throws std::invalid_argument for capacity < 1.
  explicit UniformSelector(int64_t capacity);

  void insert(int64_t slot) override;
  // One rng.below(size) per draw; probability 1 / size. Allocates nothing.
  void erase(int64_t slot) override;
  void sample(Rng& rng, int64_t oldest, int64_t size, std::span<int64_t> slots,
              std::span<double> probabilities) override;
  double mass(int64_t size) const override { return static_cast<double>(size); }
  double min_weight(int64_t) const override { return 1.0; }
  bool prioritized() const override { return false; }
  void set_priority(int64_t slot, double priority) override;
  double priority(int64_t slot) const override;
  double max_priority() const override { return 1.0; }
  void set_max_priority(double p) override;
  size_t memory_bytes() const override { return 0; }

 private:
  int64_t capacity_;
  int64_t filled_ = 0;  // slots [0, filled_) have been written
};

}  // namespace polyak::replay
