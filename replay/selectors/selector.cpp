#include "replay/selectors/selector.h"

#include <string>

namespace polyak::replay {

SelectorKind parse_selector_kind(std::string_view name) {
  if (name == "uniform") return SelectorKind::kUniform;
  if (name == "prioritized") return SelectorKind::kPrioritized;
  throw std::invalid_argument("replay selector '" + std::string(name) + "' unknown; allowed: uniform, prioritized");
}

const char* selector_name(SelectorKind kind) {
  return kind == SelectorKind::kPrioritized ? "prioritized" : "uniform";
}

std::unique_ptr<Selector> make_selector(SelectorKind kind, int64_t capacity, double priority_exponent) {
  if (kind == SelectorKind::kPrioritized) return make_prioritized_selector(capacity, priority_exponent);
  return make_uniform_selector(capacity);
}

}  // namespace polyak::replay
