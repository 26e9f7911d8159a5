// CRC-32C (Castagnoli; reflected polynomial 0x82F63B78, as in iSCSI, ext4 and LevelDB):
// the checksum of the replay journal's records and snapshots.
//
// Incremental: start with 0 and pass the previous result back in, so
//   crc32c(crc32c(0, a, na), b, nb) == crc32c(0, a ++ b, na + nb).
// Pure functions of their arguments: safe from any thread and in a forked child.
#pragma once

#include <cstddef>
#include <cstdint>

namespace polyak {

// SSE4.2 `crc32` instructions when the build targets them (-march=native on x86-64),
// else crc32c_portable. About 8 bytes per 3 cycles on one core.
uint32_t crc32c(uint32_t crc, const void* data, size_t n);

// The table-driven version (one byte per step), the fallback of crc32c. Exposed so a
// test can hold the hardware path to it.
uint32_t crc32c_portable(uint32_t crc, const void* data, size_t n);

// Whether crc32c uses the SSE4.2 instructions in this build.
bool crc32c_is_hardware();

}  // namespace polyak
