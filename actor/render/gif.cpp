#include "actor/render/gif.h"

#include <fcntl.h>
#include <gif_lib.h>
#include <unistd.h>

#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <memory>
#include <stdexcept>
#include <unordered_map>

namespace polyak {
namespace {

struct MapDeleter {
  void operator()(ColorMapObject* map) const { GifFreeMapObject(map); }
};
using ColorMap = std::unique_ptr<ColorMapObject, MapDeleter>;

// GIF colour tables have 2^k entries (k >= 1); unused entries stay black.
ColorMap make_map(const std::vector<GifColorType>& colors) {
  int size = 2;
  while (size < int(colors.size())) size *= 2;
  ColorMap map(GifMakeMapObject(size, nullptr));
  if (!map) throw std::bad_alloc();
  for (int i = 0; i < size; ++i) map->Colors[i] = i < int(colors.size()) ? colors[size_t(i)] : GifColorType{0, 0, 0};
  return map;
}

// The frame's own colours when there are at most 256 (the renderer's usual case), else
// nothing (the caller quantises).
bool exact_palette(const Canvas& frame, std::vector<GifColorType>& colors, std::vector<unsigned char>& indices) {
  colors.clear();
  std::unordered_map<uint32_t, unsigned char> index_of;
  const auto pixels = frame.pixels();
  uint32_t last_key = ~0u;  // runs of one colour skip the lookup
  unsigned char last_index = 0;
  for (size_t p = 0; p < indices.size(); ++p) {
    const uint8_t r = pixels[3 * p], g = pixels[3 * p + 1], b = pixels[3 * p + 2];
    const uint32_t key = uint32_t(r) << 16 | uint32_t(g) << 8 | b;
    if (key != last_key) {
      auto [it, added] = index_of.try_emplace(key, static_cast<unsigned char>(colors.size()));
      if (added) {
        if (colors.size() == 256) return false;
        colors.push_back({r, g, b});
      }
      last_key = key;
      last_index = it->second;
    }
    indices[p] = last_index;
  }
  return true;
}

}  // namespace

GifWriter::GifWriter(const std::string& path, int width, int height, double frame_interval_s)
    : path_(path), width_(width), height_(height), interval_cs_(frame_interval_s * 100) {
  if (width < 1 || height < 1 || width > 65535 || height > 65535) {
    throw std::invalid_argument("gif: frame size " + std::to_string(width) + "x" + std::to_string(height) +
                                " is outside 1..65535");
  }
  if (!(frame_interval_s > 0)) throw std::invalid_argument("gif: the frame interval must be > 0 s");
  indices_.resize(size_t(width) * size_t(height));
  // Opened here rather than by EGifOpenFileName, which creates files mode 0600: a video is
  // for sharing, so the usual 0666 less the umask.
  const int fd = open(path.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0666);
  if (fd < 0) throw std::runtime_error("cannot create " + path + ": " + std::strerror(errno));
  int error = 0;
  gif_ = EGifOpenFileHandle(fd, &error);  // owns fd from here on success
  if (!gif_) {                            // (giflib 5.2 fails only before taking it)
    close(fd);
    std::remove(path.c_str());
    throw std::runtime_error("cannot create " + path + ": " + GifErrorString(error));
  }
  try {
    EGifSetGifVersion(gif_, true);  // GIF89a: needed for delays and the loop extension
    check(EGifPutScreenDesc(gif_, width, height, 8, 0, nullptr), "screen descriptor");
    // Netscape's application extension: sub-block 1, loop count 0 = forever.
    static const unsigned char loop_forever[3] = {1, 0, 0};
    check(EGifPutExtensionLeader(gif_, APPLICATION_EXT_FUNC_CODE), "loop extension");
    check(EGifPutExtensionBlock(gif_, 11, "NETSCAPE2.0"), "loop extension");
    check(EGifPutExtensionBlock(gif_, 3, loop_forever), "loop extension");
    check(EGifPutExtensionTrailer(gif_), "loop extension");
  } catch (...) {
    EGifCloseFile(gif_, &error);
    std::remove(path_.c_str());
    throw;
  }
}

GifWriter::~GifWriter() {
  if (!gif_) return;
  int error = 0;
  EGifCloseFile(gif_, &error);
  std::remove(path_.c_str());
}

void GifWriter::check(int giflib_result, const char* what) {
  if (giflib_result != GIF_ERROR) return;
  throw std::runtime_error("writing " + path_ + " (" + what + "): " + GifErrorString(gif_->Error));
}

void GifWriter::add_frame(const Canvas& frame) {
  if (!gif_) throw std::logic_error("gif: " + path_ + " is already finished");
  if (frame.width() != width_ || frame.height() != height_) {
    throw std::invalid_argument("gif: a " + std::to_string(frame.width()) + "x" + std::to_string(frame.height()) +
                                " frame for a " + std::to_string(width_) + "x" + std::to_string(height_) + " video");
  }
  std::vector<GifColorType> colors;
  if (!exact_palette(frame, colors, indices_)) {
    // Median cut wants the channels apart.
    const size_t n = indices_.size();
    std::vector<GifByteType> r(n), g(n), b(n);
    for (size_t p = 0; p < n; ++p) {
      r[p] = frame.pixels()[3 * p];
      g[p] = frame.pixels()[3 * p + 1];
      b[p] = frame.pixels()[3 * p + 2];
    }
    int size = 256;
    colors.assign(256, GifColorType{0, 0, 0});
    if (GifQuantizeBuffer(unsigned(width_), unsigned(height_), &size, r.data(), g.data(), b.data(), indices_.data(),
                          colors.data()) == GIF_ERROR) {
      throw std::runtime_error("writing " + path_ + ": giflib could not reduce a frame to 256 colours");
    }
    colors.resize(size_t(size));
  }
  const ColorMap map = make_map(colors);

  GraphicsControlBlock control{};
  control.DisposalMode = DISPOSAL_UNSPECIFIED;  // every frame covers the whole screen
  control.TransparentColor = NO_TRANSPARENT_COLOR;
  control.DelayTime = int(std::lround((frames_ + 1) * interval_cs_) - std::lround(frames_ * interval_cs_));
  GifByteType extension[4];
  const size_t extension_size = EGifGCBToExtension(&control, extension);
  check(EGifPutExtension(gif_, GRAPHICS_EXT_FUNC_CODE, int(extension_size), extension), "frame delay");
  check(EGifPutImageDesc(gif_, 0, 0, width_, height_, false, map.get()), "image descriptor");
  check(EGifPutLine(gif_, indices_.data(), int(indices_.size())), "pixels");
  ++frames_;
}

void GifWriter::finish() {
  if (!gif_) return;
  int error = 0;
  const int result = EGifCloseFile(gif_, &error);  // frees gif_ whatever the result
  gif_ = nullptr;
  if (result == GIF_ERROR) {
    std::remove(path_.c_str());
    throw std::runtime_error("writing " + path_ + ": " + GifErrorString(error));
  }
}

}  // namespace polyak
