// zstd for image frames: what goes in comes out, and what cannot be read (garbage, a
// truncated frame, a bomb that would decompress past the bound) is named, not written.
#include "common/frame_compression.h"

#include <gtest/gtest.h>

#include <string>
#include <vector>

#include "common/rng.h"

namespace polyak {
namespace {

std::vector<uint8_t> frames(size_t n) {
  // Patches of a few grey levels, as rendered frames have, with some noise.
  Rng rng(1);
  std::vector<uint8_t> bytes(n);
  for (size_t i = 0; i < n; ++i) bytes[i] = uint8_t(((i / 97) % 3) * 60 + (rng.below(8) == 0 ? rng.below(256) : 0));
  return bytes;
}

TEST(FrameCompressionTest, RoundTripsAndShrinksRenderedLikeFrames) {
  const auto in = frames(64 * 9216);
  FrameCompressor compressor(in.size());
  FrameDecompressor decompressor(in.size());
  const auto packed = compressor.compress(in);
  EXPECT_LT(packed.size(), in.size() / 2);
  std::string problem;
  const auto out = decompressor.decompress(packed, problem);
  EXPECT_EQ(problem, "");
  EXPECT_EQ(std::vector<uint8_t>(out.begin(), out.end()), in);
}

TEST(FrameCompressionTest, NamesWhatCannotBeReadAndGivesNothing) {
  const auto in = frames(10000);
  FrameCompressor compressor(in.size());
  const auto packed = compressor.compress(in);
  const std::vector<uint8_t> copy(packed.begin(), packed.end());
  std::string problem;
  FrameDecompressor small(9999);  // one byte short
  EXPECT_TRUE(small.decompress(copy, problem).empty());
  EXPECT_NE(problem.find("decompress to 10000 bytes, more than the 9999 allowed"), std::string::npos) << problem;
  FrameDecompressor decompressor(in.size());
  const std::vector<uint8_t> garbage(100, 0x5a);
  EXPECT_TRUE(decompressor.decompress(garbage, problem).empty());
  EXPECT_NE(problem.find("not zstd-compressed"), std::string::npos) << problem;
  const std::vector<uint8_t> truncated(copy.begin(), copy.begin() + long(copy.size() / 2));
  EXPECT_TRUE(decompressor.decompress(truncated, problem).empty());
  EXPECT_NE(problem.find("cannot be read"), std::string::npos) << problem;
  EXPECT_THROW(compressor.compress(frames(10001)), std::logic_error);  // more than it was made for
}

}  // namespace
}  // namespace polyak
