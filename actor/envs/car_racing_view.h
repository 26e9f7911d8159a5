// What CarRacing-v3 shows: Gymnasium 1.4.0's CarRacing._render and Car.draw
// (gymnasium/envs/box2d/car_racing.py, car_dynamics.py), drawn on a PygameSurface
// (actor/render/pygame_surface.h) with pygame's own rules, so the frame is Gymnasium's.
//
// A frame: a black 1000 x 800 surface; the camera follows the car and turns with it (the
// car a quarter of the height from the top before the flip), zooming in from 0.6 to 16.2
// pixels per unit over the first second; the playfield in the background colour, 400
// checkerboard grass squares, the road tiles and kerbs (anti-aliased outline + fill, each
// drawn only when a vertex lies near the window), skid marks (human view only), the wheels
// with their turning white stripes, the hull; then the vertical flip, the black indicator
// bar (speed, the four wheels' angular velocities, steering, gyro). "state_pixels" scales it
// smoothly to 96 x 96, "rgb_array" (the human view) to 600 x 400.
//
// Two ways to the 96 x 96 observation. state_pixels_exact draws the 1000 x 800 frame on a
// PygameSurface and scales it with pygame's smoothscale: Gymnasium's pixels bit for bit (but
// for the return counter below), about 1 ms a frame. state_pixels draws the same polygons,
// mapped to 96 x 96, straight onto a CoverageCanvas (actor/render/coverage_canvas.h) with
// their exact area coverage: what the box filter of a sharp frame gives, without drawing it,
// in a few tens of microseconds. Their difference (the big frame's pixel rounding and
// anti-aliased edges, the compositing of shared edges) is measured against the exact frames
// in tests/actor/envs/car_racing_view_test.cpp and against Gymnasium in
// tests/actor/envs/car_racing_pixels_test.cpp.
//
// Not drawn: the return counter Gymnasium writes in the bar's bottom-left corner with
// pygame's FreeSans Bold (a font this port does not carry). Its difference is bounded by
// the pixels the digits cover and measured in tests/actor/envs/car_racing_pixels_test.cpp.
#pragma once

#include <cstdint>
#include <span>
#include <vector>

#include "actor/envs/car_dynamics.h"
#include "actor/envs/car_racing_track.h"
#include "actor/render/coverage_canvas.h"
#include "actor/render/pygame_surface.h"

namespace polyak {

// The state a frame is drawn from.
struct CarRacingScene {
  const Track* track = nullptr;
  std::span<const Rgbd> tile_colors;  // per tile, as drawn now
  Rgbd bg_color{}, grass_color{};
  const Car* car = nullptr;
  double t = 0;  // seconds since reset (self.t), for the zoom
};

// pygame.math.Vector2(v).rotate_rad(angle) (pygame/src_c/math.c _vector2_rotate_helper): the
// angle reduced to [0, 2 pi); multiples of 90 degrees within 1e-6 are exact swaps; otherwise
// (cos a x - sin a y, sin a x + cos a y). The angle's part is done once, at construction:
// a frame turns every vertex by the same angle.
class PygameRotation {
 public:
  explicit PygameRotation(double angle);
  Vec2d operator()(const Vec2d& v) const;

 private:
  int quarter_turns_ = -1;  // 0-3: an exact swap; -1: sine and cosine
  double s_ = 0, c_ = 1;
};

// The pygame primitives a frame is drawn with, in the 1000 x 800 window's pixel coordinates.
class CarRacingPainter {
 public:
  using Vertex = PygameSurface::Vertex;
  virtual ~CarRacingPainter() = default;
  virtual void fill(Rgb8 color) = 0;
  virtual void gfx_polygon(std::span<const Vertex> points, Rgb8 color) = 0;  // aapolygon + filled_polygon
  virtual void polygon(std::span<const Vertex> points, Rgb8 color) = 0;      // pygame.draw.polygon
  virtual void flip_vertical() = 0;
};

class CarRacingView {
 public:
  static constexpr int kWindowW = 1000, kWindowH = 800;  // WINDOW_W, WINDOW_H

  CarRacingView();

  // _render("state_pixels"): 96 * 96 * 3 RGB bytes, row-major, drawn by area coverage at
  // 96 x 96. Allocates nothing.
  void state_pixels(const CarRacingScene& scene, std::span<uint8_t> out);
  // The same frame drawn at 1000 x 800 as pygame draws it and smooth-scaled: Gymnasium's.
  // Allocates nothing after the first call.
  void state_pixels_exact(const CarRacingScene& scene, std::span<uint8_t> out);
  // _render("rgb_array"): 600 * 400 * 3 RGB bytes, row-major, skid marks included.
  void rgb_array(const CarRacingScene& scene, std::span<uint8_t> out);
  // The 1000 x 800 surface of the latest frame, before scaling.
  const PygameSurface& surface() const { return surface_; }

 private:
  void draw(const CarRacingScene& scene, bool skid_marks, CarRacingPainter& painter);
  void draw_road(const CarRacingScene& scene, double zoom, const Vec2d& translation, const PygameRotation& rotate,
                 CarRacingPainter& painter);
  void draw_car(const Car& car, double zoom, const Vec2d& translation, const PygameRotation& rotate, bool skid_marks,
                CarRacingPainter& painter);
  void draw_indicators(const Car& car, CarRacingPainter& painter);

  PygameSurface surface_;
  CoverageCanvas coverage_;
  std::vector<PygameSurface::Vertex> points_;  // scratch
  std::vector<CoverageCanvas::Point> coverage_points_;  // scratch of the coverage painter
};


}  // namespace polyak
