// A software raster canvas: RGB pixels drawn without any display, for environment frames
// (rollout --frames, episode videos, pixel observations later).
//
// Drawing is in world coordinates: set_view() maps a world rectangle onto the canvas with
// y pointing up, as Box2D and Gymnasium's renderers have it. Shapes are filled with
// even-odd scanline rasterisation at pixel centres (no anti-aliasing), so frames are
// deterministic bit for bit: a pixel is painted when its centre lies inside the shape, with
// left and top edges inclusive and right and bottom edges exclusive (in pixel space), so two
// shapes sharing an edge never both paint the pixels along it.
//
// Allocates only in the constructor: drawing reuses scratch space reserved there for
// polygons of up to kReservedVertices vertices; a larger polygon grows it once (and that
// call allocates). write_png allocates (libpng's structures).
#pragma once

#include <array>
#include <cstdint>
#include <span>
#include <string>
#include <vector>

namespace polyak {

struct Rgb {
  uint8_t r = 0, g = 0, b = 0;
  friend bool operator==(const Rgb&, const Rgb&) = default;
};

using Point = std::array<double, 2>;  // world coordinates (x right, y up)

// Pixels and the view transform. A value: copies and moves like one. Not thread-safe.
class Canvas {
 public:
  // Polygons with up to this many vertices draw without allocating.
  static constexpr int kReservedVertices = 1024;

  // Throws std::invalid_argument unless 1 <= width, height <= 16384. Starts black, with the
  // identity view (world units are pixels, origin at the bottom-left corner).
  Canvas(int width, int height);

  int width() const { return width_; }
  int height() const { return height_; }
  // RGB bytes, row-major, top row first (width * height * 3).
  std::span<const uint8_t> pixels() const { return pixels_; }
  // Pixel (x right, y down from the top row). Throws std::out_of_range outside the canvas.
  Rgb at(int x, int y) const;

  void clear(Rgb color);
  // Replaces every pixel: `rgb` holds width * height * 3 bytes, row-major, top row first
  // (an image drawn elsewhere, e.g. CarRacing's pygame-exact frame). Throws
  // std::invalid_argument on another size.
  void set_pixels(std::span<const uint8_t> rgb);
  // World point (x0, y0) lands on the bottom-left pixel corner; `scale` pixels per world unit.
  // Throws std::invalid_argument unless scale is finite and > 0 and x0, y0 are finite.
  void set_view(double x0, double y0, double scale);
  double scale() const { return scale_; }

  // Even-odd fill of one closed polygon (the last point joins the first; self-intersections
  // and holes reached through a zero-width slit follow the even-odd rule). Parts outside the
  // canvas are clipped; a polygon with a non-finite coordinate draws nothing.
  void fill_polygon(std::span<const Point> points, Rgb color);
  // Pixels whose centre lies within `radius` world units of `centre`.
  void fill_circle(Point centre, double radius, Rgb color);
  // A segment `width_px` pixels wide (at least one pixel), drawn as a quad with round caps
  // (a disc of diameter width_px at each end), so a polyline has round joins.
  void draw_line(Point a, Point b, Rgb color, double width_px = 1.0);
  // Consecutive segments through `points` (open: the last point does not join the first).
  void draw_polyline(std::span<const Point> points, Rgb color, double width_px = 1.0);

 private:
  // World -> pixel coordinates (x right, y down), fractional.
  Point to_pixel(Point p) const;
  void fill_pixel_polygon(std::span<const Point> pixel_points, Rgb color);
  void fill_pixel_circle(Point centre, double radius, Rgb color);
  void fill_span(int row, double x_begin, double x_end, Rgb color);

  int width_, height_;
  double x0_ = 0, y0_ = 0, scale_ = 1;
  std::vector<uint8_t> pixels_;
  std::vector<double> crossings_;  // scanline scratch
  std::vector<Point> scratch_;     // transformed points
};

// Writes the canvas as an 8-bit RGB PNG (non-interlaced). Throws std::runtime_error naming
// the path and the reason (cannot open, libpng error, write error); a partly written regular
// file is removed.
void write_png(const Canvas& canvas, const std::string& path);

}  // namespace polyak
