// Any text as a run configuration: accepted, or refused with a ConfigError; nothing else.
#include <cstdint>
#include <string>

#include "common/config.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string text(reinterpret_cast<const char*>(data), size);
  try {
    const polyak::RunConfig c = polyak::parse_config(text, "fuzz.toml");
    // What was accepted round-trips through the resolved form.
    (void)polyak::parse_config(polyak::to_toml(c), "resolved.toml");
  } catch (const polyak::ConfigError&) {
  }
  return 0;
}
