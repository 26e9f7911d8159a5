// CRC-32C: the standard check value, RFC 3720's test vectors, incremental use, and the
// SSE4.2 path held to the portable table.
#include "common/crc32c.h"

#include <gtest/gtest.h>

#include <cstdint>
#include <random>
#include <string>
#include <vector>

namespace polyak {
namespace {

TEST(Crc32cTest, MatchesTheStandardCheckValue) {
  const std::string digits = "123456789";
  EXPECT_EQ(crc32c(0, digits.data(), digits.size()), 0xE3069283u);
  EXPECT_EQ(crc32c_portable(0, digits.data(), digits.size()), 0xE3069283u);
}

TEST(Crc32cTest, MatchesRfc3720TestVectors) {
  // RFC 3720 (iSCSI), appendix B.4.
  std::vector<uint8_t> zeros(32, 0x00), ones(32, 0xFF), ascending(32), descending(32);
  for (int i = 0; i < 32; ++i) {
    ascending[i] = uint8_t(i);
    descending[i] = uint8_t(31 - i);
  }
  EXPECT_EQ(crc32c(0, zeros.data(), 32), 0x8A9136AAu);
  EXPECT_EQ(crc32c(0, ones.data(), 32), 0x62A8AB43u);
  EXPECT_EQ(crc32c(0, ascending.data(), 32), 0x46DD794Eu);
  EXPECT_EQ(crc32c(0, descending.data(), 32), 0x113FDB5Cu);
}

TEST(Crc32cTest, EmptyInputLeavesTheCrcUnchanged) {
  EXPECT_EQ(crc32c(0, nullptr, 0), 0u);
  EXPECT_EQ(crc32c(0xE3069283u, nullptr, 0), 0xE3069283u);
}

TEST(Crc32cTest, IncrementalEqualsOneShotAtEverySplit) {
  std::mt19937 gen(7);
  std::vector<uint8_t> data(301);
  for (auto& b : data) b = uint8_t(gen());
  const uint32_t whole = crc32c(0, data.data(), data.size());
  for (size_t split = 0; split <= data.size(); ++split) {
    const uint32_t head = crc32c(0, data.data(), split);
    EXPECT_EQ(crc32c(head, data.data() + split, data.size() - split), whole) << "split " << split;
  }
}

TEST(Crc32cTest, HardwarePathEqualsPortableTableAtAllLengthsAndAlignments) {
  if (!crc32c_is_hardware()) GTEST_SKIP() << "built without SSE4.2: crc32c is the portable path";
  std::mt19937 gen(11);
  std::vector<uint8_t> data(1024 + 8);
  for (auto& b : data) b = uint8_t(gen());
  for (size_t offset = 0; offset < 8; ++offset) {      // every alignment of the 8-byte loads
    for (size_t n = 0; n <= 1024; n += (n < 64 ? 1 : 37)) {
      const uint32_t seed = uint32_t(gen());            // arbitrary incoming crc
      EXPECT_EQ(crc32c(seed, data.data() + offset, n), crc32c_portable(seed, data.data() + offset, n))
          << "offset " << offset << " length " << n;
    }
  }
}

}  // namespace
}  // namespace polyak
