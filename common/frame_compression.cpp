#include "common/frame_compression.h"

#include <zstd.h>

#include <new>
#include <stdexcept>

namespace polyak {

FrameCompressor::FrameCompressor(std::size_t max_bytes, int level)
    : context_(ZSTD_createCCtx()), level_(level), max_bytes_(max_bytes), out_(ZSTD_compressBound(max_bytes)) {
  if (context_ == nullptr) throw std::bad_alloc();
}

FrameCompressor::~FrameCompressor() { ZSTD_freeCCtx(context_); }

std::span<const uint8_t> FrameCompressor::compress(std::span<const uint8_t> frames) {
  if (frames.size() > max_bytes_) {
    throw std::logic_error("FrameCompressor: " + std::to_string(frames.size()) + " bytes, more than the " +
                           std::to_string(max_bytes_) + " it was made for");
  }
  const std::size_t n = ZSTD_compressCCtx(context_, out_.data(), out_.size(), frames.data(), frames.size(), level_);
  if (ZSTD_isError(n)) throw std::runtime_error(std::string("zstd could not compress frames: ") + ZSTD_getErrorName(n));
  return {out_.data(), n};
}

FrameDecompressor::FrameDecompressor(std::size_t max_bytes) : context_(ZSTD_createDCtx()), out_(max_bytes) {
  if (context_ == nullptr) throw std::bad_alloc();
}

FrameDecompressor::~FrameDecompressor() { ZSTD_freeDCtx(context_); }

std::span<const uint8_t> FrameDecompressor::decompress(std::span<const uint8_t> compressed, std::string& problem) {
  problem.clear();
  const unsigned long long declared = ZSTD_getFrameContentSize(compressed.data(), compressed.size());
  if (declared == ZSTD_CONTENTSIZE_ERROR) {
    problem = "the frames are not zstd-compressed data (" + std::to_string(compressed.size()) + " bytes)";
    return {};
  }
  if (declared != ZSTD_CONTENTSIZE_UNKNOWN && declared > out_.size()) {
    problem = "the frames decompress to " + std::to_string(declared) + " bytes, more than the " +
              std::to_string(out_.size()) + " allowed";
    return {};
  }
  // Writing into a buffer of out_.size() bytes: zstd stops with an error rather than past it.
  const std::size_t n = ZSTD_decompressDCtx(context_, out_.data(), out_.size(), compressed.data(), compressed.size());
  if (ZSTD_isError(n)) {
    problem = std::string("the compressed frames cannot be read: ") + ZSTD_getErrorName(n) + " (at most " +
              std::to_string(out_.size()) + " bytes allowed)";
    return {};
  }
  return {out_.data(), n};
}

}  // namespace polyak
