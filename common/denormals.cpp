#include "common/denormals.h"

#if defined(__SSE__)
#include <xmmintrin.h>
#endif

namespace polyak {

bool flush_denormals_to_zero() {
#if defined(__SSE__)
  // FTZ (bit 15): subnormal results become 0. DAZ (bit 6): subnormal inputs read as 0.
  _mm_setcsr(_mm_getcsr() | 0x8040u);
  return true;
#else
  return false;
#endif
}

}  // namespace polyak
