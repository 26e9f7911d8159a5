#include "actor/render/coverage_canvas.h"

#include <algorithm>
#include <bit>
#include <cmath>
#include <stdexcept>
#include <string>
#include <utility>
#if defined(__AVX2__)
#include <immintrin.h>
#endif

namespace polyak {
namespace {

// The integral of min(max(k + 1 - t, 0), 1) dt up to x, shifted by a constant, with u = x - k:
// the part of cell k's width right of a point moving from the left to x.
double right_part_integral(double u) {
  if (u <= 0) return u;
  if (u >= 1) return 0.5;
  return u - 0.5 * u * u;
}

}  // namespace

CoverageCanvas::CoverageCanvas(int width, int height) : width_(width), height_(height) {
  if (width < 1 || height < 1 || width > 4096 || height > 4096) {
    throw std::invalid_argument("CoverageCanvas: size " + std::to_string(width) + " x " + std::to_string(height) +
                                " outside 1..4096");
  }
  rgb_.assign(static_cast<std::size_t>(width) * static_cast<std::size_t>(height) * 3, 0.0f);
  acc_.assign(static_cast<std::size_t>(width + 2) * static_cast<std::size_t>(height), 0.0f);
  words_ = (static_cast<std::size_t>(width) + 2 + 63) / 64;
  touched_.assign(words_ * static_cast<std::size_t>(height), 0);
}

void CoverageCanvas::fill(Rgb8 color) { pending_ = color; }

void CoverageCanvas::paint_pending() {
  if (!pending_) return;
  for (std::size_t i = 0; i < rgb_.size(); i += 3) {
    rgb_[i] = pending_->r;
    rgb_[i + 1] = pending_->g;
    rgb_[i + 2] = pending_->b;
  }
  pending_.reset();
}

bool CoverageCanvas::covers_canvas(std::span<const Point> p) const {
  auto cross = [](const Point& o, const Point& a, const Point& b) {
    return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0]);
  };
  const std::size_t n = p.size();
  double area2 = 0;
  for (std::size_t i = 0; i < n; ++i) area2 += cross({0, 0}, p[i], p[(i + 1) % n]);
  const double w = width_, h = height_;
  if (std::abs(area2) < 2 * w * h) return false;  // smaller than the canvas (or degenerate)
  const double turn = area2 > 0 ? 1 : -1;
  for (std::size_t i = 0; i < n; ++i) {  // convex: every corner turns the same way
    if (turn * cross(p[i], p[(i + 1) % n], p[(i + 2) % n]) < 0) return false;
  }
  for (const Point& corner : {Point{0, 0}, Point{w, 0}, Point{w, h}, Point{0, h}}) {
    for (std::size_t i = 0; i < n; ++i) {
      if (turn * cross(p[i], p[(i + 1) % n], corner) < 0) return false;
    }
  }
  return true;
}

void CoverageCanvas::add_edge(Point a, Point b, int cols, int rows) {
  if (a[1] == b[1]) return;  // a horizontal edge spans no height
  const double dir = a[1] < b[1] ? 1.0 : -1.0;
  if (a[1] > b[1]) std::swap(a, b);
  const double ya = std::max(a[1], 0.0), yb = std::min(b[1], double(rows));
  if (ya >= yb) return;
  const double dxdy = (b[0] - a[0]) / (b[1] - a[1]);
  const std::size_t stride = static_cast<std::size_t>(cols) + 2;
  for (int r = static_cast<int>(ya); r < rows && r < yb; ++r) {
    const double y0 = std::max(ya, double(r)), y1 = std::min(yb, double(r + 1));
    if (y1 <= y0) continue;
    const double d = dir * (y1 - y0);  // the signed height this edge spans in row r
    double x0 = std::clamp(a[0] + (y0 - a[1]) * dxdy, 0.0, double(cols));
    double x1 = std::clamp(a[0] + (y1 - a[1]) * dxdy, 0.0, double(cols));
    if (x0 > x1) std::swap(x0, x1);
    float* row = acc_.data() + static_cast<std::size_t>(r) * stride;
    const int k0 = static_cast<int>(x0), k1 = static_cast<int>(x1);
    uint64_t* bits = touched_.data() + static_cast<std::size_t>(r) * words_;
    for (int k = k0; k <= k1 + 1; ++k) bits[k >> 6] |= uint64_t{1} << (k & 63);
    if (k0 == k1) {  // within one cell: the part right of the edge's mean x
      const double c = d * (k0 + 1 - 0.5 * (x0 + x1));
      row[k0] += float(c);
      row[k0 + 1] += float(d - c);
      continue;
    }
    // Cell k's share: d times the mean, over the edge, of the part of the cell right of it.
    const double inv = 1.0 / (x1 - x0);
    double before = 0;
    for (int k = k0; k <= k1; ++k) {
      const double c = d * (right_part_integral(x1 - k) - right_part_integral(x0 - k)) * inv;
      row[k] += float(c - before);
      before = c;
    }
    row[k1 + 1] += float(d - before);
  }
}

void CoverageCanvas::add_clamped_edge(Point a, Point b, int cols, int rows) {
  // Parts left of the box count at its left side (they cover every cell right of them) and
  // parts right of it at its right side (they cover none of its cells): split the edge where
  // it crosses either side and clamp each piece.
  double ts[4] = {0, 0, 0, 1};
  int n = 1;
  for (const double side : {0.0, double(cols)}) {
    if ((a[0] < side) != (b[0] < side)) ts[n++] = (side - a[0]) / (b[0] - a[0]);
  }
  ts[n] = 1;
  if (n == 3 && ts[1] > ts[2]) std::swap(ts[1], ts[2]);  // the crossings in order along the edge
  for (int i = 0; i < n; ++i) {
    auto at = [&](double t) {
      return Point{std::clamp(a[0] + t * (b[0] - a[0]), 0.0, double(cols)), a[1] + t * (b[1] - a[1])};
    };
    add_edge(at(ts[i]), at(ts[i + 1]), cols, rows);
  }
}

void CoverageCanvas::fill_polygon(std::span<const Point> points, Rgb8 color) {
  if (points.size() < 3) return;
  if (covers_canvas(points)) {  // a background: nothing under it shows
    pending_ = color;
    return;
  }
  double minx = points[0][0], maxx = minx, miny = points[0][1], maxy = miny;
  for (const Point& p : points) {
    minx = std::min(minx, p[0]);
    maxx = std::max(maxx, p[0]);
    miny = std::min(miny, p[1]);
    maxy = std::max(maxy, p[1]);
  }
  const int x0 = static_cast<int>(std::clamp(std::floor(minx), 0.0, double(width_)));
  const int x1 = static_cast<int>(std::clamp(std::ceil(maxx), 0.0, double(width_)));
  const int y0 = static_cast<int>(std::clamp(std::floor(miny), 0.0, double(height_)));
  const int y1 = static_cast<int>(std::clamp(std::ceil(maxy), 0.0, double(height_)));
  if (x0 >= x1 || y0 >= y1) return;
  paint_pending();
  const int cols = x1 - x0, rows = y1 - y0;
  for (std::size_t i = 0; i < points.size(); ++i) {
    const Point& p = points[i];
    const Point& q = points[(i + 1) % points.size()];
    add_clamped_edge({p[0] - x0, p[1] - y0}, {q[0] - x0, q[1] - y0}, cols, rows);
  }
  const float c[3] = {float(color.r), float(color.g), float(color.b)};
  const std::size_t stride = static_cast<std::size_t>(cols) + 2;
  for (int r = 0; r < rows; ++r) {
    float* acc = acc_.data() + static_cast<std::size_t>(r) * stride;
    float* row = rgb_.data() + (static_cast<std::size_t>(y0 + r) * static_cast<std::size_t>(width_) + static_cast<std::size_t>(x0)) * 3;
    // Between two cells an edge touched, the coverage is constant: one run at a time, the
    // touched cells found by their bits.
    uint64_t* bits = touched_.data() + static_cast<std::size_t>(r) * words_;
    double sum = 0;
    float cover = 0;
    int start = 0;
    for (std::size_t w = 0; w < words_; ++w) {
      for (uint64_t b = std::exchange(bits[w], 0); b != 0; b &= b - 1) {
        const int k = static_cast<int>(w * 64) + std::countr_zero(b);
        if (k >= cols) continue;  // the two cells right of the box: only cleared
        composite_run(row + 3 * start, k - start, c, cover);
        sum += acc[k];
        acc[k] = 0;
        cover = std::min(float(std::abs(sum)), 1.0f);
        start = k;
      }
    }
    composite_run(row + 3 * start, cols - start, c, cover);
    acc[cols] = 0;
    acc[cols + 1] = 0;
  }
}

void CoverageCanvas::composite_run(float* px, int n, const float c[3], float cover) {
  if (cover <= 1e-6f) return;
  if (cover >= 1.0f) {  // inside: the colour itself
    for (int i = 0; i < n; ++i, px += 3) {
      px[0] = c[0];
      px[1] = c[1];
      px[2] = c[2];
    }
    return;
  }
  for (int i = 0; i < n; ++i, px += 3) {
    px[0] += (c[0] - px[0]) * cover;
    px[1] += (c[1] - px[1]) * cover;
    px[2] += (c[2] - px[2]) * cover;
  }
}

void CoverageCanvas::to_rgb(std::span<uint8_t> out, int darken) const {
  if (out.size() != rgb_.size()) {
    throw std::invalid_argument("CoverageCanvas::to_rgb: " + std::to_string(out.size()) + " bytes for " +
                                std::to_string(rgb_.size()));
  }
  if (pending_) {  // one colour everywhere
    const Rgb8 c = *pending_;
    for (std::size_t i = 0; i < out.size(); i += 3) {
      out[i] = static_cast<uint8_t>(std::max(int(c.r) - darken, 0));
      out[i + 1] = static_cast<uint8_t>(std::max(int(c.g) - darken, 0));
      out[i + 2] = static_cast<uint8_t>(std::max(int(c.b) - darken, 0));
    }
    return;
  }
  // Every value lies in [0, 255] (colours composited by convex weights): adding 0.5 and
  // truncating rounds it.
  const float* in = rgb_.data();
  uint8_t* o = out.data();
  const std::size_t n = rgb_.size();
  std::size_t i = 0;
#if defined(__AVX2__)
  const __m256 half = _mm256_set1_ps(0.5f);
  const __m256i dark = _mm256_set1_epi32(darken);
  for (; i + 16 <= n; i += 16) {
    const __m256i a = _mm256_sub_epi32(_mm256_cvttps_epi32(_mm256_add_ps(_mm256_loadu_ps(in + i), half)), dark);
    const __m256i b = _mm256_sub_epi32(_mm256_cvttps_epi32(_mm256_add_ps(_mm256_loadu_ps(in + i + 8), half)), dark);
    // Saturating packs clamp to [0, 255]; they interleave 128-bit lanes, which the permute undoes.
    const __m256i words = _mm256_permute4x64_epi64(_mm256_packs_epi32(a, b), 0xD8);
    const __m128i bytes = _mm_packus_epi16(_mm256_castsi256_si128(words), _mm256_extracti128_si256(words, 1));
    _mm_storeu_si128(reinterpret_cast<__m128i*>(o + i), bytes);
  }
#endif
  for (; i < n; ++i) {
    const int v = static_cast<int>(in[i] + 0.5f) - darken;
    o[i] = static_cast<uint8_t>(v < 0 ? 0 : (v > 255 ? 255 : v));
  }
}

std::array<float, 3> CoverageCanvas::at(int x, int y) const {
  if (pending_) return {float(pending_->r), float(pending_->g), float(pending_->b)};
  const std::size_t i = (static_cast<std::size_t>(y) * static_cast<std::size_t>(width_) + static_cast<std::size_t>(x)) * 3;
  return {rgb_[i], rgb_[i + 1], rgb_[i + 2]};
}

}  // namespace polyak
