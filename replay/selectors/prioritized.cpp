#include "replay/selectors/prioritized.h"

#include <algorithm>
#include <cfloat>
#include <cmath>
#include <sstream>
#include <stdexcept>
#include <string>

namespace polyak::replay {
namespace {

int64_t checked_capacity(int64_t capacity) {
  if (capacity < 1) {
    throw std::invalid_argument("prioritized selector needs capacity >= 1, got " + std::to_string(capacity));
  }
  return capacity;
}

}  // namespace

PrioritizedSelector::PrioritizedSelector(int64_t capacity, double priority_exponent)
    : exponent_(priority_exponent),
      weight_limit_(DBL_MAX / (2.0 * static_cast<double>(checked_capacity(capacity)))),
      priorities_(static_cast<size_t>(capacity), 0.0),
      tree_(capacity) {
  if (!std::isfinite(priority_exponent) || priority_exponent < 0.0) {
    std::ostringstream os;
    os << "priority exponent is " << priority_exponent << "; it must be a finite number >= 0";
    throw std::invalid_argument(os.str());
  }
  if (std::pow(kPriorityFloor, priority_exponent) < DBL_MIN) {
    std::ostringstream os;
    os << "priority exponent " << priority_exponent << " makes the weight of the 1e-6 priority floor ("
       << std::pow(kPriorityFloor, priority_exponent)
       << ") smaller than the smallest normal double; use at most " << std::log(DBL_MIN) / std::log(kPriorityFloor);
    throw std::invalid_argument(os.str());
  }
}

double PrioritizedSelector::weight(double priority) const {
  return std::pow(std::max(priority, kPriorityFloor), exponent_);
}

void PrioritizedSelector::check_weight(double priority, const char* what, int64_t slot) const {
  check_priority(priority, what, slot);
  if (weight(priority) <= weight_limit_) return;
  std::ostringstream os;
  os << what;
  if (slot >= 0) os << " for slot " << slot;
  os << " is " << priority << ", whose weight " << weight(priority) << " (exponent " << exponent_
     << ") is above " << weight_limit_ << ", the limit that keeps the total of "
     << tree_.capacity() << " slots finite";
  throw std::invalid_argument(os.str());
}

void PrioritizedSelector::insert(int64_t slot) {
  check_slot(slot, tree_.capacity());
  priorities_[static_cast<size_t>(slot)] = max_priority_;
  tree_.set(slot, weight(max_priority_));
  filled_ = std::max(filled_, slot + 1);
}

void PrioritizedSelector::erase(int64_t slot) {
  check_slot(slot, tree_.capacity());
  priorities_[static_cast<size_t>(slot)] = 0.0;
  tree_.set(slot, 0.0);
}

// The sum tree holds weight only where a transition is stored: `oldest` and `size` are not needed.
void PrioritizedSelector::sample(Rng& rng, int64_t, int64_t, std::span<int64_t> slots,
                                 std::span<double> probabilities) {
  const double total = tree_.total();
  for (size_t i = 0; i < slots.size(); ++i) {
    const int64_t slot = tree_.find(rng.uniform() * total);
    slots[i] = slot;
    probabilities[i] = tree_.value(slot) / total;
  }
}

void PrioritizedSelector::set_priority(int64_t slot, double priority) {
  if (slot < 0 || slot >= filled_) {
    throw std::out_of_range("selector slot " + std::to_string(slot) + " holds no transition (" +
                            std::to_string(filled_) + " slots written)");
  }
  check_weight(priority, "priority", slot);
  priorities_[static_cast<size_t>(slot)] = priority;
  tree_.set(slot, weight(priority));
  max_priority_ = std::max(max_priority_, priority);
}

double PrioritizedSelector::priority(int64_t slot) const {
  check_slot(slot, tree_.capacity());
  return priorities_[static_cast<size_t>(slot)];
}

void PrioritizedSelector::set_max_priority(double p) {
  check_weight(p, "max priority", -1);
  max_priority_ = p;
}

size_t PrioritizedSelector::memory_bytes() const {
  return priorities_.capacity() * sizeof(double) + tree_.memory_bytes();
}

std::unique_ptr<Selector> make_prioritized_selector(int64_t capacity, double priority_exponent) {
  return std::make_unique<PrioritizedSelector>(capacity, priority_exponent);
}

}  // namespace polyak::replay
