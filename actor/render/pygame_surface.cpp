#include "actor/render/pygame_surface.h"

#include <immintrin.h>

#include <algorithm>
#include <cassert>
#include <cstdlib>
#include <stdexcept>
#include <string>

namespace polyak {
namespace {

// XRGB8888, pygame's default 32-bit surface format.
constexpr uint32_t kRmask = 0x00ff0000, kGmask = 0x0000ff00, kBmask = 0x000000ff;
constexpr uint32_t kRshift = 16, kGshift = 8, kBshift = 0;

uint32_t map_rgb(Rgb8 c) { return (uint32_t(c.r) << 16) | (uint32_t(c.g) << 8) | uint32_t(c.b); }

// SDL_gfx's (Sint16) of an int: the low 16 bits.
int16_t s16(int v) { return static_cast<int16_t>(static_cast<uint16_t>(static_cast<uint32_t>(v) & 0xffffu)); }

// C's (Sint16)(float) on x86-64 as GCC compiles it: cvttss2si to 32 bits (0x80000000 when out
// of range), then the low 16 bits.
int16_t s16_of_float(float f) {
  int32_t i = (f >= -2147483648.0f && f < 2147483648.0f) ? static_cast<int32_t>(f) : INT32_MIN;
  return s16(i);
}

// Python's int(float) for a pixel coordinate (pygame: PyNumber_Long then (Sint16), or (int)).
int truncate(double v) {
  if (!(v > -2147483648.0 && v < 2147483648.0)) return 0;  // never for a drawn frame
  return static_cast<int>(v);
}

int32_t wrap32(int64_t v) { return static_cast<int32_t>(static_cast<uint32_t>(static_cast<uint64_t>(v))); }

// SDL_gfx Cohen-Sutherland codes.
constexpr int kClipLeft = 0x1, kClipRight = 0x2, kClipBottom = 0x4, kClipTop = 0x8;

int clip_encode(int16_t x, int16_t y, int16_t left, int16_t top, int16_t right, int16_t bottom) {
  int code = 0;
  if (x < left) {
    code |= kClipLeft;
  } else if (x > right) {
    code |= kClipRight;
  }
  if (y < top) {
    code |= kClipTop;
  } else if (y > bottom) {
    code |= kClipBottom;
  }
  return code;
}

// SDL_gfx's _clipLine: Cohen-Sutherland against [0, right] x [0, bottom], each step moving
// the outside endpoint (swapped to be the first) onto an edge with a float slope. Returns
// whether anything is left to draw.
bool clip_line(int16_t& x1, int16_t& y1, int16_t& x2, int16_t& y2, int16_t right, int16_t bottom) {
  const int16_t left = 0, top = 0;
  while (true) {
    int code1 = clip_encode(x1, y1, left, top, right, bottom);
    int code2 = clip_encode(x2, y2, left, top, right, bottom);
    if (!(code1 | code2)) return true;  // accept
    if (code1 & code2) return false;    // reject
    if (!code1) {
      std::swap(x1, x2);
      std::swap(y1, y2);
      std::swap(code1, code2);
    }
    float m;
    if (x2 != x1) {
      m = static_cast<float>(y2 - y1) / static_cast<float>(x2 - x1);
    } else {
      m = 1.0f;
    }
    if (code1 & kClipLeft) {
      y1 = s16(y1 + s16_of_float(static_cast<float>(left - x1) * m));
      x1 = left;
    } else if (code1 & kClipRight) {
      y1 = s16(y1 + s16_of_float(static_cast<float>(right - x1) * m));
      x1 = right;
    } else if (code1 & kClipBottom) {
      if (x2 != x1) x1 = s16(x1 + s16_of_float(static_cast<float>(bottom - y1) / m));
      y1 = bottom;
    } else if (code1 & kClipTop) {
      if (x2 != x1) x1 = s16(x1 + s16_of_float(static_cast<float>(top - y1) / m));
      y1 = top;
    }
  }
}

}  // namespace

PygameSurface::PygameSurface(int width, int height) : width_(width), height_(height) {
  if (width < 1 || height < 1 || width > 16384 || height > 16384) {
    throw std::invalid_argument("PygameSurface: size " + std::to_string(width) + " x " + std::to_string(height) +
                                " is outside 1..16384");
  }
  pixels_.assign(static_cast<std::size_t>(width) * static_cast<std::size_t>(height), 0u);
  crossings_.reserve(64);
}

Rgb8 PygameSurface::at(int x, int y) const {
  assert(x >= 0 && x < width_ && y >= 0 && y < height_);
  const uint32_t p = raw(x, y);
  return {uint8_t(p >> 16), uint8_t(p >> 8), uint8_t(p)};
}

void PygameSurface::fill(Rgb8 color) { std::fill(pixels_.begin(), pixels_.end(), map_rgb(color)); }

// _putPixelAlpha, 32 bpp, DEFAULT_ALPHA_PIXEL_ROUTINE: unsigned 32-bit arithmetic on the
// masked channels, as written (the wrap-around of a negative difference included).
void PygameSurface::gfx_pixel(int x, int y, Rgb8 c, uint32_t alpha) {
  if (x < 0 || x > width_ - 1 || y < 0 || y > height_ - 1) return;
  uint32_t& pixel = pixels_[static_cast<std::size_t>(y) * static_cast<std::size_t>(width_) + static_cast<std::size_t>(x)];
  const uint32_t color = map_rgb(c);
  if (alpha == 255) {
    pixel = color;
    return;
  }
  const uint32_t dc = pixel;
  const uint32_t r = ((dc & kRmask) + (((((color & kRmask) - (dc & kRmask)) >> kRshift) * alpha >> 8) << kRshift)) & kRmask;
  const uint32_t g = ((dc & kGmask) + (((((color & kGmask) - (dc & kGmask)) >> kGshift) * alpha >> 8) << kGshift)) & kGmask;
  const uint32_t b = ((dc & kBmask) + (((((color & kBmask) - (dc & kBmask)) >> kBshift) * alpha >> 8) << kBshift)) & kBmask;
  pixel = r | g | b;
}

// hlineColor at alpha 255: x1 and x2 swapped if needed, clipped, both ends drawn.
void PygameSurface::gfx_hline(int x1, int x2, int y, Rgb8 c) {
  int16_t a = s16(x1), b = s16(x2);
  const int16_t yy = s16(y);
  if (a > b) std::swap(a, b);
  if (b < 0 || a > width_ - 1 || yy < 0 || yy > height_ - 1) return;
  const int lo = std::max<int>(a, 0), hi = std::min<int>(b, width_ - 1);
  uint32_t* row = pixels_.data() + static_cast<std::size_t>(yy) * static_cast<std::size_t>(width_);
  std::fill(row + lo, row + hi + 1, map_rgb(c));
}

void PygameSurface::gfx_vline(int x, int y1, int y2, Rgb8 c) {
  int16_t a = s16(y1), b = s16(y2);
  const int16_t xx = s16(x);
  if (a > b) std::swap(a, b);
  if (xx < 0 || xx > width_ - 1 || b < 0 || a > height_ - 1) return;
  const int lo = std::max<int>(a, 0), hi = std::min<int>(b, height_ - 1);
  const uint32_t color = map_rgb(c);
  for (int y = lo; y <= hi; ++y) pixels_[static_cast<std::size_t>(y) * static_cast<std::size_t>(width_) + static_cast<std::size_t>(xx)] = color;
}

// _aalineColor(dst, x1, y1, x2, y2, color, draw_endpoint = 0) at alpha 255.
void PygameSurface::gfx_aaline(int16_t x1, int16_t y1, int16_t x2, int16_t y2, Rgb8 c) {
  if (!clip_line(x1, y1, x2, y2, s16(width_ - 1), s16(height_ - 1))) return;

  int32_t xx0 = x1, yy0 = y1, xx1 = x2, yy1 = y2;
  if (yy0 > yy1) {
    std::swap(yy0, yy1);
    std::swap(xx0, xx1);
  }
  int dx = xx1 - xx0;
  int dy = yy1 - yy0;
  if (dx == 0) {  // vertical
    if (dy > 0) {
      gfx_vline(x1, yy0, yy0 + dy, c);
    } else {
      gfx_pixel(x1, y1, c, 255);
    }
    return;
  }
  if (dy == 0) {  // horizontal
    gfx_hline(xx0, xx0 + dx, y1, c);
    return;
  }
  int xdir = 1;
  if (dx < 0) {
    xdir = -1;
    dx = -dx;
  }
  uint32_t erracc = 0;
  constexpr uint32_t kIntShift = 32 - 8;  // AAbits = 8
  // The initial pixel in the foreground colour: the first endpoint as clipped, not reordered.
  gfx_pixel(x1, y1, c, 255);
  // pixelColorWeightNolock: alpha (255 * weight) >> 8.
  auto weighted = [&](int x, int y, uint32_t weight) { gfx_pixel(s16(x), s16(y), c, (255u * weight) >> 8); };
  if (dy > dx) {
    // y-major; the 16.16 step in unsigned 32-bit as the int expression wraps.
    const uint32_t erradj = (static_cast<uint32_t>(dx << 16) / static_cast<uint32_t>(dy)) << 16;
    int x0pxdir = xx0 + xdir;
    while (--dy) {
      const uint32_t erracctmp = erracc;
      erracc += erradj;
      if (erracc <= erracctmp) {
        xx0 = x0pxdir;
        x0pxdir += xdir;
      }
      yy0++;
      const uint32_t wgt = (erracc >> kIntShift) & 255;
      weighted(xx0, yy0, 255 - wgt);
      weighted(x0pxdir, yy0, wgt);
    }
  } else {
    // x-major (a diagonal too: its step, 1.0 in 16.16, shifts out to 0 in 32 bits, as in
    // SDL_gfx, so such a line is drawn along its first row).
    const uint32_t erradj = (static_cast<uint32_t>(dy << 16) / static_cast<uint32_t>(dx)) << 16;
    int y0p1 = yy0 + 1;
    while (--dx) {
      const uint32_t erracctmp = erracc;
      erracc += erradj;
      if (erracc <= erracctmp) {
        yy0 = y0p1;
        y0p1++;
      }
      xx0 += xdir;
      const uint32_t wgt = (erracc >> kIntShift) & 255;
      weighted(xx0, yy0, 255 - wgt);
      weighted(xx0, y0p1, wgt);
    }
  }
}

void PygameSurface::gfx_aapolygon(std::span<const Vertex> points, Rgb8 c) {
  const std::size_t n = points.size();
  if (n < 3) return;
  auto vx = [&](std::size_t i) { return s16(truncate(points[i][0])); };
  auto vy = [&](std::size_t i) { return s16(truncate(points[i][1])); };
  for (std::size_t i = 1; i < n; ++i) gfx_aaline(vx(i - 1), vy(i - 1), vx(i), vy(i), c);
  gfx_aaline(vx(n - 1), vy(n - 1), vx(0), vy(0), c);
}

// filledPolygonColorMT: rows from min to max y; for each, the crossings of the edges that
// span it (upper end included, lower end excluded, except on the last row) in 16.16 fixed
// point, sorted, and runs between pairs rounded inwards.
void PygameSurface::gfx_filled_polygon(std::span<const Vertex> points, Rgb8 c) {
  const std::size_t n = points.size();
  if (n < 3) return;
  int miny = s16(truncate(points[0][1])), maxy = miny;
  for (std::size_t i = 1; i < n; ++i) {
    const int y = s16(truncate(points[i][1]));
    if (y < miny) {
      miny = y;
    } else if (y > maxy) {
      maxy = y;
    }
  }
  // SDL_gfx scans every row from miny to maxy and clips each run; rows outside the surface
  // draw nothing, so only the visible ones are scanned (the same pixels). maxy stays the
  // polygon's own: it decides which edges count on the last row.
  for (int y = std::max(miny, 0); y <= std::min(maxy, height_ - 1); ++y) {
    crossings_.clear();
    for (std::size_t i = 0; i < n; ++i) {
      const std::size_t ind1 = i == 0 ? n - 1 : i - 1, ind2 = i == 0 ? 0 : i;
      int y1 = s16(truncate(points[ind1][1])), y2 = s16(truncate(points[ind2][1]));
      int x1, x2;
      if (y1 < y2) {
        x1 = s16(truncate(points[ind1][0]));
        x2 = s16(truncate(points[ind2][0]));
      } else if (y1 > y2) {
        std::swap(y1, y2);
        x2 = s16(truncate(points[ind1][0]));
        x1 = s16(truncate(points[ind2][0]));
      } else {
        continue;
      }
      if ((y >= y1 && y < y2) || (y == maxy && y > y1 && y <= y2)) {
        // ((65536 * (y - y1)) / (y2 - y1)) * (x2 - x1) + (65536 * x1), in 32-bit int (wrapping
        // as the C code does on x86-64, where coordinates near the Sint16 limits overflow).
        const int32_t num = wrap32(int64_t(65536) * (y - y1));
        const int64_t v = int64_t(num / (y2 - y1)) * (x2 - x1) + int64_t(65536) * x1;
        crossings_.push_back(wrap32(v));
      }
    }
    std::sort(crossings_.begin(), crossings_.end());
    for (std::size_t i = 0; i + 1 < crossings_.size(); i += 2) {
      int xa = crossings_[i] + 1;
      xa = (xa >> 16) + ((xa & 32768) >> 15);
      int xb = crossings_[i + 1] - 1;
      xb = (xb >> 16) + ((xb & 32768) >> 15);
      gfx_hline(xa, xb, y, c);
    }
  }
}

void PygameSurface::draw_hline_clip(int x1, int y, int x2, Rgb8 c) {
  if (y < 0 || y >= height_) return;
  if (x2 < x1) std::swap(x1, x2);
  x1 = std::max(x1, 0);
  x2 = std::min(x2, width_ - 1);
  if (x2 < 0 || x1 >= width_) return;
  uint32_t* row = pixels_.data() + static_cast<std::size_t>(y) * static_cast<std::size_t>(width_);
  std::fill(row + x1, row + x2 + 1, map_rgb(c));
}

// draw.c draw_fillpoly.
void PygameSurface::draw_polygon(std::span<const Vertex> points, Rgb8 c) {
  const std::size_t n = points.size();
  if (n < 3) return;
  auto px = [&](std::size_t i) { return truncate(points[i][0]); };
  auto py = [&](std::size_t i) { return truncate(points[i][1]); };
  double miny = py(0), maxy = py(0);
  for (std::size_t i = 1; i < n; ++i) {
    miny = std::min(miny, double(py(i)));
    maxy = std::max(maxy, double(py(i)));
  }
  if (miny == maxy) {  // a polygon one pixel high
    int minx = px(0), maxx = px(0);
    for (std::size_t i = 1; i < n; ++i) {
      minx = std::min(minx, px(i));
      maxx = std::max(maxx, px(i));
    }
    draw_hline_clip(minx, static_cast<int>(miny), maxx, c);
    return;
  }
  // Rows outside the surface draw nothing (drawhorzlineclipbounding returns): skipped.
  for (double y = std::max(miny, 0.0); y <= std::min(maxy, double(height_ - 1)); y++) {
    crossings_.clear();
    for (std::size_t i = 0; i < n; ++i) {
      const std::size_t prev = i ? i - 1 : n - 1;
      double y1 = py(prev), y2 = py(i), x1, x2;
      if (y1 < y2) {
        x1 = px(prev);
        x2 = px(i);
      } else if (y1 > y2) {
        y2 = py(prev);
        y1 = py(i);
        x2 = px(prev);
        x1 = px(i);
      } else {
        continue;
      }
      if ((y >= y1 && y < y2) || (y == maxy && y2 == maxy)) {
        crossings_.push_back(static_cast<int>((y - y1) * (x2 - x1) / (y2 - y1) + x1));
      }
    }
    std::sort(crossings_.begin(), crossings_.end());
    for (std::size_t i = 0; i + 1 < crossings_.size(); i += 2) {
      draw_hline_clip(crossings_[i], static_cast<int>(y), crossings_[i + 1], c);
    }
  }
  // Horizontal edges strictly between the top and bottom rows, which the scan can miss.
  for (std::size_t i = 0; i < n; ++i) {
    const std::size_t prev = i ? i - 1 : n - 1;
    const double y = py(i);
    if (miny < y && py(prev) == y && y < maxy) draw_hline_clip(px(i), static_cast<int>(y), px(prev), c);
  }
}

void PygameSurface::flip_vertical() {
  const auto w = static_cast<std::size_t>(width_);
  for (int top = 0, bottom = height_ - 1; top < bottom; ++top, --bottom) {
    std::swap_ranges(pixels_.begin() + static_cast<std::ptrdiff_t>(static_cast<std::size_t>(top) * w),
                     pixels_.begin() + static_cast<std::ptrdiff_t>(static_cast<std::size_t>(top + 1) * w),
                     pixels_.begin() + static_cast<std::ptrdiff_t>(static_cast<std::size_t>(bottom) * w));
  }
}

// filter_shrink_X_SSE then filter_shrink_Y_SSE (pygame/src_c/scale_mmx64_gcc.c), fused: each
// source row is shrunk in x and folded into the y accumulators at once, so nothing but one
// row of out_w pixels is kept. The MMX code's operations are mirrored on SSE registers (4
// 16-bit lanes per pixel: B, G, R, X): accumulate with paddw, weigh a boundary pixel with
// pmulhuw(pixel << 2, weight in 2.14), output pmulhuw(sum, reciprocal) saturated by packuswb.
// The counters run as in pygame: a boundary wherever the remaining span is <= 0x4000.
void PygameSurface::smoothscale(int out_w, int out_h, std::span<uint8_t> rgb_out) const {
  if (out_w < 1 || out_h < 1 || out_w >= width_ || out_h >= height_) {
    throw std::invalid_argument("PygameSurface::smoothscale: only shrinking is implemented");
  }
  if (rgb_out.size() != static_cast<std::size_t>(out_w) * static_cast<std::size_t>(out_h) * 3) {
    throw std::invalid_argument("PygameSurface::smoothscale: output must hold out_w * out_h * 3 bytes");
  }
  plan_shrink(out_w, out_h);
  const auto ow = static_cast<std::size_t>(out_w);
  const __m128i zero = _mm_setzero_si128();
  const __m128i xrecip = _mm_set1_epi16(static_cast<short>(x_recip_));
  const __m128i yrecip = _mm_set1_epi16(static_cast<short>(y_recip_));
  std::fill(y_acc_.begin(), y_acc_.end(), 0);
  std::size_t out_row = 0;
  for (int y = 0; y < height_; ++y) {
    // X: one source row to ow pixels, as 16-bit lanes (4 per pixel) in x_row_.
    const uint32_t* src = pixels_.data() + static_cast<std::size_t>(y) * static_cast<std::size_t>(width_);
    __m128i carry = zero;
    for (std::size_t j = 0; j < ow; ++j) {
      const XColumn& c = x_plan_[j];
      __m128i acc2 = zero;  // two pixels' lanes side by side
      int x = c.first;
      for (; x + 1 < c.boundary; x += 2) {
        acc2 = _mm_add_epi16(acc2, _mm_cvtepu8_epi16(_mm_loadl_epi64(reinterpret_cast<const __m128i*>(src + x))));
      }
      __m128i acc = _mm_add_epi16(carry, _mm_add_epi16(acc2, _mm_srli_si128(acc2, 8)));
      if (x < c.boundary) acc = _mm_add_epi16(acc, _mm_cvtepu8_epi16(_mm_cvtsi32_si128(static_cast<int>(src[x]))));
      const __m128i px4 = _mm_slli_epi16(_mm_cvtepu8_epi16(_mm_cvtsi32_si128(static_cast<int>(src[c.boundary]))), 2);
      const __m128i sum = _mm_add_epi16(acc, _mm_mulhi_epu16(px4, _mm_set1_epi16(static_cast<short>(c.weight))));
      carry = _mm_mulhi_epu16(px4, _mm_set1_epi16(static_cast<short>(0x4000 - c.weight)));
      const __m128i out = _mm_packus_epi16(_mm_mulhi_epu16(sum, xrecip), zero);  // 4 bytes
      _mm_storel_epi64(reinterpret_cast<__m128i*>(x_row_.data() + j * 4), _mm_cvtepu8_epi16(out));
    }
    // Y: fold the row into the accumulators, or close an output row at a boundary.
    const YRow& r = y_plan_[static_cast<std::size_t>(y)];
    if (!r.boundary) {
      for (std::size_t i = 0; i < ow * 4; i += 8) {
        const __m128i a = _mm_loadu_si128(reinterpret_cast<const __m128i*>(y_acc_.data() + i));
        const __m128i v = _mm_loadu_si128(reinterpret_cast<const __m128i*>(x_row_.data() + i));
        _mm_storeu_si128(reinterpret_cast<__m128i*>(y_acc_.data() + i), _mm_add_epi16(a, v));
      }
      continue;
    }
    const __m128i yc = _mm_set1_epi16(static_cast<short>(r.weight));
    const __m128i yfrac = _mm_set1_epi16(static_cast<short>(0x4000 - r.weight));
    uint8_t* dst = rgb_out.data() + out_row * ow * 3;
    for (std::size_t i = 0; i < ow * 4; i += 8) {  // two pixels at a time
      const __m128i a = _mm_loadu_si128(reinterpret_cast<const __m128i*>(y_acc_.data() + i));
      const __m128i v4 = _mm_slli_epi16(_mm_loadu_si128(reinterpret_cast<const __m128i*>(x_row_.data() + i)), 2);
      _mm_storeu_si128(reinterpret_cast<__m128i*>(y_acc_.data() + i), _mm_mulhi_epu16(v4, yfrac));
      const __m128i sum = _mm_add_epi16(a, _mm_mulhi_epu16(v4, yc));
      const __m128i out = _mm_packus_epi16(_mm_mulhi_epu16(sum, yrecip), zero);  // B G R X B G R X
      alignas(16) uint8_t bytes[16];
      _mm_store_si128(reinterpret_cast<__m128i*>(bytes), out);
      const std::size_t px = i / 4;
      dst[px * 3 + 0] = bytes[2];
      dst[px * 3 + 1] = bytes[1];
      dst[px * 3 + 2] = bytes[0];
      if (px + 1 < ow) {
        dst[px * 3 + 3] = bytes[6];
        dst[px * 3 + 4] = bytes[5];
        dst[px * 3 + 5] = bytes[4];
      }
    }
    ++out_row;
  }
}

// The counters of filter_shrink_X_SSE and filter_shrink_Y_SSE, run once per size: which
// source pixels a column sums whole, where its boundary pixel is and its weight.
void PygameSurface::plan_shrink(int out_w, int out_h) const {
  if (plan_w_ == out_w && plan_h_ == out_h) return;
  x_plan_.clear();
  const int xspace = 0x04000 * width_ / out_w;
  x_recip_ = 0x40000000 / xspace;
  uint32_t counter = static_cast<uint32_t>(xspace);
  int first = 0;
  for (int x = 0; x < width_; ++x) {
    if (counter > 0x4000) {
      counter -= 0x4000;
    } else {
      x_plan_.push_back({first, x, static_cast<int>(counter)});
      first = x + 1;
      counter += static_cast<uint32_t>(xspace) - 0x4000;
    }
  }
  y_plan_.assign(static_cast<std::size_t>(height_), {});
  const int yspace = 0x4000 * height_ / out_h;
  y_recip_ = 0x40000000 / yspace;
  counter = static_cast<uint32_t>(yspace);
  int rows = 0;
  for (int y = 0; y < height_; ++y) {
    if (counter > 0x4000) {
      counter -= 0x4000;
    } else {
      y_plan_[static_cast<std::size_t>(y)] = {true, static_cast<int>(counter)};
      ++rows;
      counter += static_cast<uint32_t>(yspace) - 0x4000;
    }
  }
  if (static_cast<int>(x_plan_.size()) != out_w || rows != out_h) {
    throw std::logic_error("PygameSurface::smoothscale: the filter's counters give " + std::to_string(x_plan_.size()) +
                           " x " + std::to_string(rows) + " outputs for " + std::to_string(out_w) + " x " +
                           std::to_string(out_h));
  }
  // Two pixels of lanes at a time: room for an odd width's last pair.
  x_row_.assign(static_cast<std::size_t>(out_w + 1) * 4, 0);
  y_acc_.assign(static_cast<std::size_t>(out_w + 1) * 4, 0);
  plan_w_ = out_w;
  plan_h_ = out_h;
}

}  // namespace polyak
