// Any bytes as a learner checkpoint (state.bin with a matching MANIFEST, so the hash check
// passes and the Cap'n Proto decoding is what gets fuzzed): loaded, or refused with
// std::runtime_error; never crashes.
#include <unistd.h>

#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iomanip>
#include <sstream>
#include <stdexcept>

#include "common/crc32c.h"
#include "learner/checkpoint.h"
#include "learner/td3.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  static const std::string dir = [] {
    char name[] = "/tmp/polyak-fuzz-checkpoint-XXXXXX";
    if (!mkdtemp(name)) std::abort();
    return std::string(name);
  }();
  static polyak::learner::Td3 td3([] {
    polyak::learner::Td3Options o;
    o.obs_dim = 3;
    o.action_dim = 1;
    o.hidden = {4, 4};
    o.batch_size = 2;
    return o;
  }());
  std::ofstream(dir + "/state.bin", std::ios::binary).write(reinterpret_cast<const char*>(data), std::streamsize(size));
  char manifest[96];  // the line MANIFEST holds: size and CRC-32C
  std::snprintf(manifest, sizeof manifest, "state.bin %zu crc32c:%08x\n", size, polyak::crc32c(0, data, size));
  std::ofstream(dir + "/MANIFEST") << manifest;
  try {
    (void)polyak::learner::load_checkpoint(dir, td3);
  } catch (const std::runtime_error&) {
  } catch (const std::out_of_range&) {
  } catch (const std::invalid_argument&) {
  }
  return 0;
}
