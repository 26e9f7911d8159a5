// A sum tree over a fixed number of non-negative leaves: the total, and the leaf whose
// prefix interval contains a point, in O(log n). The index structure behind proportional
// prioritized replay (Schaul et al. 2016, "Prioritized Experience Replay", appendix B.2.1).
//
// Any capacity, not only powers of two: level 0 holds the n leaves, each level above holds
// ceil(half) of the one below (node j sums children 2j and 2j + 1, a missing child counting
// as 0), up to a single root; about 2n doubles in all, allocated once at construction. set()
// recomputes the path to the root from the children, so repeated updates do not drift: a
// tree whose leaves are all set back to 0 has a total of exactly 0. Beside the sums, the same
// levels hold the smallest positive leaf below each node (zero leaves and missing children
// count as +infinity), so min_positive() is O(1) too: what the importance weights of
// prioritized replay are normalised by (Schaul et al. 2016, Algorithm 1, line 10: the largest
// weight of the whole buffer is the smallest probability's). Not thread-safe.
#pragma once

#include <cstddef>
#include <cstdint>
#include <vector>

namespace polyak::replay {

class SumTree {
 public:
  // All leaves start at 0. Throws std::invalid_argument for capacity < 1.
  explicit SumTree(int64_t capacity);

  int64_t capacity() const { return capacity_; }

  // Sets a leaf's value; O(log n), allocates nothing. Throws std::out_of_range for a leaf
  // outside [0, capacity) and std::invalid_argument for a value that is NaN, infinite or
  // negative (nothing changed). The caller keeps the total finite.
  void set(int64_t leaf, double value);

  double value(int64_t leaf) const { return nodes_[static_cast<size_t>(leaf)]; }
  double total() const { return nodes_.back(); }
  // The smallest positive leaf; +infinity while every leaf is 0.
  double min_positive() const { return mins_.back(); }

  // The leaf i with prefix(i) <= u < prefix(i) + value(i), where prefix(i) is the sum of
  // the leaves before i; O(log n), allocates nothing. Never returns a zero-valued leaf:
  // u at or above the total (as rounding can make u = uniform() * total()) gives the last
  // positive leaf, u below 0 the first. Requires total() > 0 (else returns 0).
  int64_t find(double u) const;

  // Bytes of the node array.
  size_t memory_bytes() const { return (nodes_.capacity() + mins_.capacity()) * sizeof(double); }

 private:
  int64_t capacity_;
  std::vector<int64_t> level_offset_;  // where level k starts in nodes_ (0 = leaves)
  std::vector<int64_t> level_size_;    // nodes in level k; the last level is the root alone
  std::vector<double> nodes_;          // every level, leaves first, root last
  std::vector<double> mins_;           // as nodes_, the smallest positive leaf below (+inf: none)
};

}  // namespace polyak::replay
