// A small RGB canvas that draws filled polygons with their exact area coverage: each pixel
// takes a polygon's colour in proportion to the share of its square the polygon covers,
// composited in drawing order (painter's algorithm, pixel += (colour - pixel) * coverage).
//
// This is what box-filtering a much larger, sharply drawn frame down to this size gives, up
// to the big frame's pixel rounding and edge anti-aliasing, without drawing the big frame:
// CarRacing's 96 x 96 observation (actor/envs/car_racing_view.h) is drawn here instead of on
// a 1000 x 800 surface scaled down, at a small fraction of the cost. Where two polygons
// share an edge inside one pixel, the one drawn first shows through the other's partial
// coverage by the product of the two shares (the usual compositing approximation).
//
// Coordinates are continuous: pixel (i, j) is the square [i, i + 1) x [j, j + 1), y down.
// The coverage of a polygon is computed per row as the signed area between its edges
// (each edge adds, to every cell right of it, the height it spans in that row, and to the
// cells it crosses the exact part of that height right of the edge), then a running sum
// along the row; the absolute value, capped at 1, is the coverage, so convex and simple
// polygons of either orientation are drawn exactly. Allocates only at construction.
#pragma once

#include <array>
#include <cstdint>
#include <optional>
#include <span>
#include <vector>

#include "actor/render/pygame_surface.h"

namespace polyak {

class CoverageCanvas {
 public:
  using Point = std::array<double, 2>;

  // Black. Throws std::invalid_argument unless 1 <= width, height <= 4096.
  CoverageCanvas(int width, int height);

  int width() const { return width_; }
  int height() const { return height_; }

  // The whole canvas one colour (painted when a polygon first needs what is under it).
  void fill(Rgb8 color);
  // A polygon of any number of vertices (fewer than 3 draw nothing); parts outside the
  // canvas are clipped; vertices may lie anywhere (finite). A convex one that covers the
  // whole canvas is a fill.
  void fill_polygon(std::span<const Point> points, Rgb8 color);
  // Rounded to bytes, less `darken` levels (never below 0): RGB, row-major, top row first
  // (width * height * 3 bytes).
  void to_rgb(std::span<uint8_t> out, int darken = 0) const;
  // The colour of a pixel before rounding, for tests.
  std::array<float, 3> at(int x, int y) const;

 private:
  // Adds the edge (a -> b), in coordinates relative to the polygon's box of `cols` cells
  // and `rows` rows, to the coverage accumulator.
  void add_edge(Point a, Point b, int cols, int rows);
  void add_clamped_edge(Point a, Point b, int cols, int rows);
  // Whether the polygon is convex and holds the whole canvas.
  bool covers_canvas(std::span<const Point> points) const;
  // Writes a pending fill into the pixels.
  void paint_pending();
  // n pixels from px take `color` in proportion `cover`.
  static void composite_run(float* px, int n, const float color[3], float cover);

  int width_, height_;
  std::vector<float> rgb_;   // width * height * 3, unless pending_
  std::optional<Rgb8> pending_;  // a fill not yet painted: every pixel is this colour
  std::vector<float> acc_;   // per row of a polygon's box: its cells + 2, zero between polygons
  std::vector<uint64_t> touched_;  // per row, a bit per accumulator cell an edge wrote
  std::size_t words_ = 0;          // words of touched_ per row
};

}  // namespace polyak
