// Test helper: an animated GIF decoded with giflib's DGifSlurp, frames as RGB bytes.
#pragma once

#include <gif_lib.h>

#include <cstdint>
#include <cstring>
#include <string>
#include <vector>

namespace polyak::test {

struct GifFile {
  bool ok = false;  // the file decoded
  std::string error;
  int width = 0, height = 0;
  std::vector<std::vector<uint8_t>> frames;  // RGB, row-major, top row first
  std::vector<int> delays_cs;                // per frame, from its graphics control block
  std::vector<int> palette_sizes;            // per frame: entries of the colour table used
  bool loops_forever = false;                // NETSCAPE2.0, loop count 0

  static GifFile read(const std::string& path) {
    GifFile out;
    int error = 0;
    GifFileType* gif = DGifOpenFileName(path.c_str(), &error);
    if (!gif) {
      out.error = GifErrorString(error);
      return out;
    }
    if (DGifSlurp(gif) != GIF_OK) {
      out.error = GifErrorString(gif->Error);
      DGifCloseFile(gif, &error);
      return out;
    }
    out.width = gif->SWidth;
    out.height = gif->SHeight;
    for (int i = 0; i < gif->ImageCount; ++i) {
      const SavedImage& image = gif->SavedImages[i];
      const ColorMapObject* map = image.ImageDesc.ColorMap ? image.ImageDesc.ColorMap : gif->SColorMap;
      std::vector<uint8_t> rgb;
      for (int p = 0; p < image.ImageDesc.Width * image.ImageDesc.Height; ++p) {
        const GifColorType c = map->Colors[image.RasterBits[p]];
        rgb.insert(rgb.end(), {c.Red, c.Green, c.Blue});
      }
      out.frames.push_back(std::move(rgb));
      out.palette_sizes.push_back(map->ColorCount);
      GraphicsControlBlock control{};
      out.delays_cs.push_back(DGifSavedExtensionToGCB(gif, i, &control) == GIF_OK ? control.DelayTime : -1);
      // The loop extension is the application block in front of the first image.
      for (int b = 0; i == 0 && b + 1 < image.ExtensionBlockCount; ++b) {
        const ExtensionBlock& app = image.ExtensionBlocks[b];
        const ExtensionBlock& sub = image.ExtensionBlocks[b + 1];
        if (app.Function == APPLICATION_EXT_FUNC_CODE && app.ByteCount == 11 &&
            std::memcmp(app.Bytes, "NETSCAPE2.0", 11) == 0 && sub.ByteCount == 3 && sub.Bytes[0] == 1 &&
            sub.Bytes[1] == 0 && sub.Bytes[2] == 0) {
          out.loops_forever = true;
        }
      }
    }
    DGifCloseFile(gif, &error);
    out.ok = true;
    return out;
  }
};

}  // namespace polyak::test
