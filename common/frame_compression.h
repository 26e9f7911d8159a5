// Image frames compressed on the wire: an insert message's frames as one zstd frame
// (Debian's libzstd, level 1). Grey CarRacing frames shrink about 10x at ~500 MB/s, a few
// per cent of an actor's step; the journal, which holds the messages as they came, shrinks
// with them (replay_bench --benchmark_filter=Image, README "Learning from pixels").
//
// Both sides allocate once, at construction, for the largest input they take; neither
// allocates per message. Not thread-safe: one per writer, one per shard.
#pragma once

#include <cstddef>
#include <cstdint>
#include <span>
#include <string>
#include <vector>

struct ZSTD_CCtx_s;
struct ZSTD_DCtx_s;

namespace polyak {

class FrameCompressor {
 public:
  // Takes inputs of up to max_bytes; level: zstd's (1 fastest).
  explicit FrameCompressor(std::size_t max_bytes, int level = 1);
  ~FrameCompressor();
  FrameCompressor(const FrameCompressor&) = delete;
  FrameCompressor& operator=(const FrameCompressor&) = delete;
  // The compressed bytes of `frames` (at most max_bytes), valid until the next call.
  std::span<const uint8_t> compress(std::span<const uint8_t> frames);

 private:
  ZSTD_CCtx_s* context_;
  int level_;
  std::size_t max_bytes_;
  std::vector<uint8_t> out_;
};

class FrameDecompressor {
 public:
  // Gives back at most max_bytes.
  explicit FrameDecompressor(std::size_t max_bytes);
  ~FrameDecompressor();
  FrameDecompressor(const FrameDecompressor&) = delete;
  FrameDecompressor& operator=(const FrameDecompressor&) = delete;
  // The frames `compressed` holds, valid until the next call, or "" in `problem` when they
  // cannot be read: not zstd, corrupt, or more than max_bytes (said in words, with the sizes;
  // then the span is empty). Untrusted input: nothing is written past max_bytes.
  std::span<const uint8_t> decompress(std::span<const uint8_t> compressed, std::string& problem);

 private:
  ZSTD_DCtx_s* context_;
  std::vector<uint8_t> out_;
};

}  // namespace polyak
