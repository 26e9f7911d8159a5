// Animated GIF files from canvas frames (giflib), for episode videos (`polyak eval --video`).
//
// Every frame gets a local colour table. The software renderer paints flat colours without
// anti-aliasing, so a frame holds a few dozen colours: they are stored exactly, which keeps
// the colours of the PNG frames and lets LZW compress the large flat areas well. Only a
// frame with more than 256 colours is reduced with giflib's median cut (GifQuantizeBuffer,
// 5 bits per channel), so any canvas still encodes. The file loops forever (NETSCAPE2.0).
#pragma once

#include <string>
#include <vector>

#include "actor/render/canvas.h"

struct GifFileType;

namespace polyak {

// An open GIF file that frames are appended to. A resource: neither copied nor moved; not
// thread-safe. Allocates per frame (palette and index buffers).
class GifWriter {
 public:
  // Creates `path` for frames of width x height shown `frame_interval_s` seconds each.
  // Throws std::invalid_argument on a size outside 1..65535 or an interval <= 0, and
  // std::runtime_error naming the path when the file cannot be created.
  GifWriter(const std::string& path, int width, int height, double frame_interval_s);
  // Without finish(), closes and removes the partly written file.
  ~GifWriter();
  GifWriter(const GifWriter&) = delete;
  GifWriter& operator=(const GifWriter&) = delete;

  // Appends one frame. GIF delays are whole centiseconds: frame i is shown until
  // round((i + 1) * interval * 100) cs, so rounding never accumulates over a video. Throws
  // std::invalid_argument on a canvas of another size, std::runtime_error on a write error.
  void add_frame(const Canvas& frame);
  // Writes the trailer and closes the file. Throws std::runtime_error naming the path.
  void finish();

  int frames() const { return frames_; }
  const std::string& path() const { return path_; }

 private:
  void check(int giflib_result, const char* what);

  std::string path_;
  int width_, height_;
  double interval_cs_;
  GifFileType* gif_ = nullptr;
  int frames_ = 0;
  std::vector<unsigned char> indices_;  // width * height palette indices
};

}  // namespace polyak
