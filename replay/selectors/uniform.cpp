#include "replay/selectors/uniform.h"

#include <algorithm>
#include <stdexcept>
#include <string>

namespace polyak::replay {

UniformSelector::UniformSelector(int64_t capacity) : capacity_(capacity) {
  if (capacity < 1) {
    throw std::invalid_argument("uniform selector needs capacity >= 1, got " + std::to_string(capacity));
  }
}

void UniformSelector::insert(int64_t slot) {
  check_slot(slot, capacity_);
  filled_ = std::max(filled_, slot + 1);
}

void UniformSelector::erase(int64_t slot) {
  check_slot(slot, capacity_);
}

void UniformSelector::sample(Rng& rng, int64_t oldest, int64_t size, std::span<int64_t> slots,
                             std::span<double> probabilities) {
  const double p = 1.0 / static_cast<double>(size);
  for (size_t i = 0; i < slots.size(); ++i) {
    const auto index = static_cast<int64_t>(rng.below(static_cast<uint64_t>(size)));
    slots[i] = (oldest + index) % capacity_;
    probabilities[i] = p;
  }
}

void UniformSelector::set_priority(int64_t slot, double priority) {
  if (slot < 0 || slot >= filled_) {
    throw std::out_of_range("selector slot " + std::to_string(slot) + " holds no transition (" +
                            std::to_string(filled_) + " slots written)");
  }
  check_priority(priority, "priority", slot);
}

double UniformSelector::priority(int64_t slot) const {
  check_slot(slot, capacity_);
  return 1.0;
}

void UniformSelector::set_max_priority(double p) { check_priority(p, "max priority"); }

std::unique_ptr<Selector> make_uniform_selector(int64_t capacity) {
  return std::make_unique<UniformSelector>(capacity);
}

}  // namespace polyak::replay
