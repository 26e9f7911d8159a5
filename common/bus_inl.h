// Template definitions for bus.h.
#pragma once

#include <kj/exception.h>

namespace polyak::bus {

template <class Fn>
auto decode(Fn&& fn) -> decltype(fn()) {
  try {
    return fn();
  } catch (const kj::Exception& e) {
    throw BadMessage(std::string("malformed Cap'n Proto message: ") +
                     e.getDescription().cStr());
  }
}

}  // namespace polyak::bus
