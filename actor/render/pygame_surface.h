// A 32-bit pixel surface that draws exactly as pygame 2.6.1 does on a plain
// pygame.Surface((w, h)) (XRGB8888: R in bits 16-23, G in 8-15, B in 0-7, no alpha), for the
// primitives CarRacing-v3 uses, so a frame drawn here equals Gymnasium's bit for bit:
//
// - gfx_aapolygon / gfx_filled_polygon: pygame.gfxdraw.aapolygon and .filled_polygon, i.e.
//   SDL_gfx's aapolygonColor and filledPolygonColorMT (pygame/src_c/SDL_gfx/
//   SDL_gfxPrimitives.c): vertices truncated to Sint16; the fill scans rows with 16.16
//   fixed-point edge crossings, rounded inwards; the outline draws each edge with Wu's
//   anti-aliased line (8-bit weights, the endpoint left out), clipped by SDL_gfx's
//   Cohen-Sutherland clipper in float, blended with SDL_gfx's 32-bit alpha formula.
// - draw_polygon: pygame.draw.polygon with width 0 (pygame/src_c/draw.c draw_fillpoly):
//   vertices truncated to int, crossings in double, truncated, and horizontal edges redrawn.
// - flip_vertical: pygame.transform.flip(surface, False, True).
// - smoothscale: pygame.transform.smoothscale for shrinking in both directions with the SSE
//   backend pygame selects on x86-64 (pygame/src_c/scale_mmx64_gcc.c filter_shrink_X_SSE,
//   filter_shrink_Y_SSE: area averaging in 2.14 fixed point, 16-bit accumulators).
//
// Written from those sources' descriptions; checked pixel for pixel against pygame itself
// in tests/actor/render/pygame_surface_test.cpp. A reference implementation: clear rather
// than fast (CarRacing's observation has a faster path that must equal it).
#pragma once

#include <array>
#include <cstdint>
#include <span>
#include <vector>

namespace polyak {

struct Rgb8 {
  uint8_t r = 0, g = 0, b = 0;
  friend bool operator==(const Rgb8&, const Rgb8&) = default;
};

class PygameSurface {
 public:
  using Vertex = std::array<double, 2>;  // pixel coordinates as Python floats

  // Black, like a new pygame.Surface. Throws std::invalid_argument unless 1 <= w, h <= 16384.
  PygameSurface(int width, int height);

  int width() const { return width_; }
  int height() const { return height_; }
  Rgb8 at(int x, int y) const;  // no bounds check beyond an assert
  uint32_t raw(int x, int y) const { return pixels_[static_cast<std::size_t>(y) * static_cast<std::size_t>(width_) + static_cast<std::size_t>(x)]; }
  std::span<const uint32_t> data() const { return pixels_; }

  void fill(Rgb8 color);
  void gfx_aapolygon(std::span<const Vertex> points, Rgb8 color);
  void gfx_filled_polygon(std::span<const Vertex> points, Rgb8 color);
  void draw_polygon(std::span<const Vertex> points, Rgb8 color);
  void flip_vertical();
  // smoothscale to out_w x out_h (each strictly smaller than the surface's), written as RGB
  // bytes, row-major, top row first (out_w * out_h * 3 bytes). Allocates its plan and one
  // row of scratch the first time a size is asked for, nothing after.
  void smoothscale(int out_w, int out_h, std::span<uint8_t> rgb_out) const;

  // SDL_gfx primitives (public for tests): a pixel with alpha (255 writes, below blends),
  // a horizontal and a vertical run at full alpha, one anti-aliased line without endpoint.
  void gfx_pixel(int x, int y, Rgb8 color, uint32_t alpha);
  void gfx_hline(int x1, int x2, int y, Rgb8 color);
  void gfx_vline(int x, int y1, int y2, Rgb8 color);
  void gfx_aaline(int16_t x1, int16_t y1, int16_t x2, int16_t y2, Rgb8 color);

 private:
  void draw_hline_clip(int x1, int y, int x2, Rgb8 color);  // draw.c drawhorzlineclipbounding

  // smoothscale's plan for the latest size: per output column, the source pixels it sums
  // whole [first, boundary) and its boundary pixel's weight; per source row, whether it
  // closes an output row and with what weight.
  struct XColumn {
    int first = 0, boundary = 0, weight = 0;
  };
  struct YRow {
    bool boundary = false;
    int weight = 0;
  };
  void plan_shrink(int out_w, int out_h) const;

  int width_, height_;
  std::vector<uint32_t> pixels_;
  std::vector<int> crossings_;  // scanline scratch
  mutable int plan_w_ = 0, plan_h_ = 0, x_recip_ = 0, y_recip_ = 0;
  mutable std::vector<XColumn> x_plan_;
  mutable std::vector<YRow> y_plan_;
  mutable std::vector<uint16_t> x_row_, y_acc_;  // 4 lanes per output pixel
};

}  // namespace polyak
