// Any bytes as a learner checkpoint (state.bin with a matching MANIFEST, so the hash check
// passes and the Cap'n Proto decoding is what gets fuzzed): loaded, or refused with
// std::runtime_error; never crashes.
#include <unistd.h>

#include <cstdint>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iomanip>
#include <sstream>
#include <stdexcept>

#include "learner/checkpoint.h"

namespace {

uint64_t fnv1a64(const uint8_t* p, size_t n) {  // the hash MANIFEST names (FNV-1a, 64 bit)
  uint64_t h = 0xcbf29ce484222325ull;
  for (size_t i = 0; i < n; ++i) h = (h ^ p[i]) * 0x100000001b3ull;
  return h;
}

}  // namespace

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
  std::ostringstream manifest;
  manifest << "state.bin " << size << ' ' << std::hex << fnv1a64(data, size) << '\n';
  std::ofstream(dir + "/MANIFEST") << manifest.str();
  try {
    (void)polyak::learner::load_checkpoint(dir, td3);
  } catch (const std::runtime_error&) {
  } catch (const std::out_of_range&) {
  } catch (const std::invalid_argument&) {
  }
  return 0;
}
