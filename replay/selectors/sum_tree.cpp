#include "replay/selectors/sum_tree.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <sstream>
#include <stdexcept>
#include <string>

namespace polyak::replay {

SumTree::SumTree(int64_t capacity) : capacity_(capacity) {
  if (capacity < 1) {
    throw std::invalid_argument("sum tree needs capacity >= 1, got " + std::to_string(capacity));
  }
  int64_t offset = 0;
  for (int64_t n = capacity;; n = (n + 1) / 2) {
    level_offset_.push_back(offset);
    level_size_.push_back(n);
    offset += n;
    if (n == 1) break;
  }
  nodes_.assign(static_cast<size_t>(offset), 0.0);
  mins_.assign(static_cast<size_t>(offset), std::numeric_limits<double>::infinity());
}

void SumTree::set(int64_t leaf, double value) {
  if (leaf < 0 || leaf >= capacity_) {
    throw std::out_of_range("sum tree leaf " + std::to_string(leaf) + " outside [0, " +
                            std::to_string(capacity_) + ")");
  }
  if (!std::isfinite(value) || value < 0.0) {
    std::ostringstream os;
    os << "sum tree value " << value << " for leaf " << leaf << " is not a finite number >= 0";
    throw std::invalid_argument(os.str());
  }
  constexpr double kNone = std::numeric_limits<double>::infinity();
  nodes_[static_cast<size_t>(leaf)] = value;
  mins_[static_cast<size_t>(leaf)] = value > 0.0 ? value : kNone;
  int64_t j = leaf;
  for (size_t k = 1; k < level_size_.size(); ++k) {
    j /= 2;
    const size_t below = static_cast<size_t>(level_offset_[k - 1]);
    const size_t left = below + static_cast<size_t>(2 * j);
    const bool has_right = 2 * j + 1 < level_size_[k - 1];
    const size_t node = static_cast<size_t>(level_offset_[k] + j);
    nodes_[node] = nodes_[left] + (has_right ? nodes_[left + 1] : 0.0);
    mins_[node] = std::min(mins_[left], has_right ? mins_[left + 1] : kNone);
  }
}

int64_t SumTree::find(double u) const {
  int64_t j = 0;  // index within the current level; the top level is the root alone
  for (size_t k = level_size_.size() - 1; k-- > 0;) {
    const double* level = &nodes_[static_cast<size_t>(level_offset_[k])];
    const int64_t left = 2 * j;
    const double l = level[left];
    const double r = left + 1 < level_size_[k] ? level[left + 1] : 0.0;
    // Only ever step into a child with a positive sum: that is what keeps zero-valued
    // leaves and missing children out of reach when u has rounded past the total.
    if (r > 0.0 && (l <= 0.0 || u >= l)) {
      u -= l;
      j = left + 1;
    } else {
      j = left;
    }
  }
  return j;
}

}  // namespace polyak::replay
