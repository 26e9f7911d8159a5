// A software raster canvas: RGB pixels drawn without any display, for environment frames
// (rollout --frames, episode videos, pixel observations later).
//
// Drawing is in world coordinates: set_view() maps a world rectangle onto the canvas with
// y pointing up, as Box2D and Gymnasium's renderers have it. Shapes are filled with
// even-odd scanline rasterisation at pixel centres (no anti-aliasing), so frames are
// deterministic bit for bit. Allocates only in the constructor.
#pragma once

#include <array>
#include <cstdint>
#include <span>
#include <string>
#include <vector>

namespace polyak {

struct Rgb {
  uint8_t r = 0, g = 0, b = 0;
};

using Point = std::array<double, 2>;  // world coordinates (x right, y up)

class Canvas {
 public:
  Canvas(int width, int height);

  int width() const { return width_; }
  int height() const { return height_; }
  // RGB bytes, row-major, top row first (width * height * 3).
  std::span<const uint8_t> pixels() const { return pixels_; }
  Rgb at(int x, int y) const;  // pixel (x right, y down from the top row)

  void clear(Rgb color);
  // World point (x0, y0) lands on the bottom-left pixel corner; `scale` pixels per world unit.
  void set_view(double x0, double y0, double scale);

  void fill_polygon(std::span<const Point> points, Rgb color);
  void fill_circle(Point centre, double radius, Rgb color);
  // A segment `width_px` pixels wide (at least one pixel).
  void draw_line(Point a, Point b, Rgb color, double width_px = 1.0);
  void draw_polyline(std::span<const Point> points, Rgb color, double width_px = 1.0);

 private:
  // World -> pixel coordinates (x right, y down), fractional.
  Point to_pixel(Point p) const;
  void fill_pixel_polygon(std::span<const Point> pixel_points, Rgb color);

  int width_, height_;
  double x0_ = 0, y0_ = 0, scale_ = 1;
  std::vector<uint8_t> pixels_;
  std::vector<double> crossings_;  // scanline scratch
  std::vector<Point> scratch_;     // transformed points
};

// Writes the canvas as an 8-bit RGB PNG. Throws std::runtime_error naming the path.
void write_png(const Canvas& canvas, const std::string& path);

}  // namespace polyak
