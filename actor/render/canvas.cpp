#include "actor/render/canvas.h"

#include <png.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <csetjmp>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <stdexcept>

namespace polyak {
namespace {

constexpr int kMaxSide = 16384;

bool finite(Point p) { return std::isfinite(p[0]) && std::isfinite(p[1]); }

// First index i with i + 0.5 >= x (the pixel centres from x on), clamped to [0, limit]. The
// clamp happens in double so that huge coordinates never overflow an int; NaN (from an
// overflowing edge intersection) gives 0.
int first_centre_at_or_after(double x, int limit) {
  const double i = std::ceil(x - 0.5);
  if (!(i > 0)) return 0;
  return i < limit ? static_cast<int>(i) : limit;
}

}  // namespace

Canvas::Canvas(int width, int height) : width_(width), height_(height) {
  if (width < 1 || height < 1 || width > kMaxSide || height > kMaxSide) {
    throw std::invalid_argument("Canvas: size " + std::to_string(width) + "x" +
                                std::to_string(height) + " is outside 1.." +
                                std::to_string(kMaxSide) + " per side");
  }
  pixels_.assign(static_cast<std::size_t>(width) * static_cast<std::size_t>(height) * 3, 0);
  crossings_.reserve(kReservedVertices);
  scratch_.reserve(kReservedVertices);
}

Rgb Canvas::at(int x, int y) const {
  if (x < 0 || y < 0 || x >= width_ || y >= height_) {
    throw std::out_of_range("Canvas::at(" + std::to_string(x) + ", " + std::to_string(y) +
                            ") outside " + std::to_string(width_) + "x" +
                            std::to_string(height_));
  }
  const std::size_t i = (static_cast<std::size_t>(y) * width_ + x) * 3;
  return {pixels_[i], pixels_[i + 1], pixels_[i + 2]};
}

void Canvas::set_pixels(std::span<const uint8_t> rgb) {
  if (rgb.size() != pixels_.size()) {
    throw std::invalid_argument("Canvas::set_pixels: " + std::to_string(rgb.size()) + " bytes for a " +
                                std::to_string(width_) + " x " + std::to_string(height_) + " canvas (expected " +
                                std::to_string(pixels_.size()) + ")");
  }
  std::copy(rgb.begin(), rgb.end(), pixels_.begin());
}

void Canvas::clear(Rgb color) {
  for (std::size_t i = 0; i < pixels_.size(); i += 3) {
    pixels_[i] = color.r;
    pixels_[i + 1] = color.g;
    pixels_[i + 2] = color.b;
  }
}

void Canvas::set_view(double x0, double y0, double scale) {
  if (!std::isfinite(x0) || !std::isfinite(y0) || !std::isfinite(scale) || scale <= 0) {
    throw std::invalid_argument("Canvas::set_view: needs finite x0, y0 and scale > 0, got " +
                                std::to_string(x0) + ", " + std::to_string(y0) + ", " +
                                std::to_string(scale));
  }
  x0_ = x0;
  y0_ = y0;
  scale_ = scale;
}

Point Canvas::to_pixel(Point p) const {
  return {(p[0] - x0_) * scale_, height_ - (p[1] - y0_) * scale_};
}

// Paints the pixels of `row` whose centres lie in [x_begin, x_end).
void Canvas::fill_span(int row, double x_begin, double x_end, Rgb color) {
  const int begin = first_centre_at_or_after(x_begin, width_);
  const int end = first_centre_at_or_after(x_end, width_);
  uint8_t* p = pixels_.data() + (static_cast<std::size_t>(row) * width_ + begin) * 3;
  for (int x = begin; x < end; ++x, p += 3) {
    p[0] = color.r;
    p[1] = color.g;
    p[2] = color.b;
  }
}

// Scanline fill: for every row whose centre y_c lies within the polygon's vertical extent,
// collects the x where edges cross y_c (an edge counts when exactly one end has y <= y_c,
// so a vertex on the scanline is counted once), sorts them and paints between pairs.
void Canvas::fill_pixel_polygon(std::span<const Point> pts, Rgb color) {
  const std::size_t n = pts.size();
  if (n < 3) return;
  double y_min = pts[0][1], y_max = pts[0][1];
  for (const Point& p : pts) {
    if (!finite(p)) return;
    y_min = std::min(y_min, p[1]);
    y_max = std::max(y_max, p[1]);
  }
  if (crossings_.capacity() < n) crossings_.reserve(std::max<std::size_t>(n, kReservedVertices));
  const int row_begin = first_centre_at_or_after(y_min, height_);
  const int row_end = first_centre_at_or_after(y_max, height_);
  for (int row = row_begin; row < row_end; ++row) {
    const double yc = row + 0.5;
    crossings_.clear();
    for (std::size_t i = 0, j = n - 1; i < n; j = i++) {
      const Point& a = pts[j];
      const Point& b = pts[i];
      if ((a[1] <= yc) != (b[1] <= yc)) {
        crossings_.push_back(a[0] + (yc - a[1]) * (b[0] - a[0]) / (b[1] - a[1]));
      }
    }
    std::sort(crossings_.begin(), crossings_.end());
    for (std::size_t k = 0; k + 1 < crossings_.size(); k += 2) {
      fill_span(row, crossings_[k], crossings_[k + 1], color);
    }
  }
}

void Canvas::fill_pixel_circle(Point c, double r, Rgb color) {
  if (!finite(c) || !std::isfinite(r) || r <= 0) return;
  const int row_begin = first_centre_at_or_after(c[1] - r, height_);
  const int row_end = first_centre_at_or_after(c[1] + r, height_);
  for (int row = row_begin; row < row_end; ++row) {
    const double dy = row + 0.5 - c[1];
    const double dx = std::sqrt(std::max(0.0, r * r - dy * dy));
    fill_span(row, c[0] - dx, c[0] + dx, color);
  }
}

void Canvas::fill_polygon(std::span<const Point> points, Rgb color) {
  if (scratch_.capacity() < points.size()) {
    scratch_.reserve(std::max<std::size_t>(points.size(), kReservedVertices));
  }
  scratch_.clear();
  for (const Point& p : points) scratch_.push_back(to_pixel(p));
  fill_pixel_polygon(scratch_, color);
}

void Canvas::fill_circle(Point centre, double radius, Rgb color) {
  fill_pixel_circle(to_pixel(centre), radius * scale_, color);
}

void Canvas::draw_line(Point a, Point b, Rgb color, double width_px) {
  const Point pa = to_pixel(a);
  const Point pb = to_pixel(b);
  if (!finite(pa) || !finite(pb) || std::isnan(width_px)) return;
  const double half = std::max(width_px, 1.0) / 2;
  const double dx = pb[0] - pa[0];
  const double dy = pb[1] - pa[1];
  const double length = std::hypot(dx, dy);
  if (length > 0) {
    const double nx = -dy / length * half;
    const double ny = dx / length * half;
    const std::array<Point, 4> quad{Point{pa[0] + nx, pa[1] + ny}, Point{pb[0] + nx, pb[1] + ny},
                                    Point{pb[0] - nx, pb[1] - ny}, Point{pa[0] - nx, pa[1] - ny}};
    fill_pixel_polygon(quad, color);
  }
  fill_pixel_circle(pa, half, color);
  fill_pixel_circle(pb, half, color);
}

void Canvas::draw_polyline(std::span<const Point> points, Rgb color, double width_px) {
  if (points.size() == 1) draw_line(points[0], points[0], color, width_px);
  for (std::size_t i = 1; i < points.size(); ++i) {
    draw_line(points[i - 1], points[i], color, width_px);
  }
}

namespace {

// libpng reports errors through a callback that must not return. This one copies the
// message and longjmps back to the setjmp in encode_png; no C++ exception ever crosses
// libpng's C frames.
struct PngError {
  char message[256] = "";
};

[[noreturn]] void on_png_error(png_structp png, png_const_charp message) {
  auto* error = static_cast<PngError*>(png_get_error_ptr(png));
  std::snprintf(error->message, sizeof error->message, "%s", message);
  png_longjmp(png, 1);
}

void on_png_warning(png_structp, png_const_charp) {}  // warnings are not failures

// Encodes `pixels` into `file`. Plain C between setjmp and the longjmp: no object with a
// destructor lives in this frame, and `png` and `info` are not modified after setjmp, so
// they hold their values when it returns a second time. Returns false with error->message
// set on failure.
bool encode_png(std::FILE* file, const uint8_t* pixels, int width, int height, PngError* error) {
  png_structp png =
      png_create_write_struct(PNG_LIBPNG_VER_STRING, error, on_png_error, on_png_warning);
  if (png == nullptr) {
    std::snprintf(error->message, sizeof error->message, "cannot create the libpng writer");
    return false;
  }
  png_infop info = png_create_info_struct(png);
  if (info == nullptr) {
    png_destroy_write_struct(&png, nullptr);
    std::snprintf(error->message, sizeof error->message, "cannot create the libpng info");
    return false;
  }
  if (setjmp(png_jmpbuf(png))) {
    png_destroy_write_struct(&png, &info);
    return false;
  }
  png_init_io(png, file);
  png_set_IHDR(png, info, static_cast<png_uint_32>(width), static_cast<png_uint_32>(height), 8,
               PNG_COLOR_TYPE_RGB, PNG_INTERLACE_NONE, PNG_COMPRESSION_TYPE_DEFAULT,
               PNG_FILTER_TYPE_DEFAULT);
  png_write_info(png, info);
  const std::size_t stride = static_cast<std::size_t>(width) * 3;
  for (int y = 0; y < height; ++y) png_write_row(png, pixels + static_cast<std::size_t>(y) * stride);
  png_write_end(png, nullptr);
  png_destroy_write_struct(&png, &info);
  return true;
}

}  // namespace

void write_png(const Canvas& canvas, const std::string& path) {
  std::FILE* file = std::fopen(path.c_str(), "wb");
  if (file == nullptr) {
    throw std::runtime_error("write_png: cannot open " + path + ": " + std::strerror(errno));
  }
  PngError error;
  const bool encoded =
      encode_png(file, canvas.pixels().data(), canvas.width(), canvas.height(), &error);
  // fclose flushes: a full disk may only show here.
  const bool closed = std::fclose(file) == 0;
  if (!encoded || !closed) {
    const std::string reason = !encoded ? error.message : std::strerror(errno);
    // Only a regular file is ours to remove (never a device such as /dev/full).
    std::error_code ec;
    if (std::filesystem::is_regular_file(path, ec)) std::filesystem::remove(path, ec);
    throw std::runtime_error("write_png: cannot write " + path + ": " + reason);
  }
}

}  // namespace polyak
