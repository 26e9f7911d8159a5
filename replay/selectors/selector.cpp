#include "replay/selectors/selector.h"

#include <string>

namespace polyak::replay {

std::unique_ptr<Selector> make_selector(SelectorKind kind, int64_t capacity, double priority_exponent) {
  if (kind == SelectorKind::kPrioritized) return make_prioritized_selector(capacity, priority_exponent);
  return make_uniform_selector(capacity);
}

}  // namespace polyak::replay
