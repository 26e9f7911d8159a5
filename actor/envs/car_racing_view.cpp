#include "actor/envs/car_racing_view.h"

#include <box2d/box2d.h>

#include <algorithm>
#include <cmath>
#include <numbers>

namespace polyak {
namespace {

using G = CarRacingGeometry;

// car_racing.py module constants of the view.
constexpr double kZoom = 2.7;  // ZOOM: camera zoom
constexpr double kStateW = 96, kStateH = 96;
constexpr int kVideoW = 600, kVideoH = 400;
// MAX_SHAPE_DIM: the largest diagonal of a drawn shape, in pixels; polygons with no vertex
// within it of the window are skipped.
const double kMaxShapeDim = std::max({G::kGrassDim, G::kTrackWidth, G::kTrackDetailStep}) * std::sqrt(2.0) * kZoom * G::kScale;

// car_dynamics.py colours: hull (0.8, 0, 0) as [int(c * 255)], wheels black, their stripes.
constexpr Rgb8 kHullColor{204, 0, 0};
constexpr Rgb8 kWheelColor{0, 0, 0};
constexpr Rgb8 kWheelWhite{77, 77, 77};
constexpr Rgb8 kMudColor{102, 102, 0};

// pygame's colour of a sequence of numbers: each truncated (PyNumber_Long).
Rgb8 to_rgb8(const Rgbd& c) {
  auto ch = [](double v) { return static_cast<uint8_t>(std::clamp(static_cast<int>(v), 0, 255)); };
  return {ch(c[0]), ch(c[1]), ch(c[2])};
}

double np_sign(double x) { return x > 0 ? 1.0 : (x < 0 ? -1.0 : 0.0); }

// Box2D's transform * a local point, in float32 (pybox2d's `trans * v`), back to doubles.
Vec2d body_point(const b2Transform& xf, double x, double y) {
  const b2Vec2 p = b2Mul(xf, b2Vec2(static_cast<float>(x), static_cast<float>(y)));
  return {double(p.x), double(p.y)};
}

// Draws on the 1000 x 800 surface with pygame's rules.
class SurfacePainter final : public CarRacingPainter {
 public:
  explicit SurfacePainter(PygameSurface& surface) : surface_(surface) {}
  void fill(Rgb8 color) override { surface_.fill(color); }
  void gfx_polygon(std::span<const Vertex> points, Rgb8 color) override {
    surface_.gfx_aapolygon(points, color);
    surface_.gfx_filled_polygon(points, color);
  }
  void polygon(std::span<const Vertex> points, Rgb8 color) override { surface_.draw_polygon(points, color); }
  void flip_vertical() override { surface_.flip_vertical(); }

 private:
  PygameSurface& surface_;
};

// Draws the window's polygons on a smaller CoverageCanvas, mapped as smoothscale maps the
// window onto it. pygame draws a polygon at its vertices truncated to whole pixels and fills
// the pixels whose top-left corner the rounded outline encloses: the filled area is about
// the polygon moved by half a pixel right and down. The window's vertical flip is a change
// of coordinates for what was drawn before it (smoothscale's row footprints are symmetric
// about the middle): a point at height y lands at H - y.
class CoveragePainter final : public CarRacingPainter {
 public:
  CoveragePainter(CoverageCanvas& canvas, std::vector<CoverageCanvas::Point>& scratch)
      : canvas_(canvas), points_(scratch),
        sx_(double(canvas.width()) / CarRacingView::kWindowW), sy_(double(canvas.height()) / CarRacingView::kWindowH) {}
  void fill(Rgb8 color) override { canvas_.fill(color); }
  void gfx_polygon(std::span<const Vertex> points, Rgb8 color) override { polygon(points, color); }
  void polygon(std::span<const Vertex> points, Rgb8 color) override {
    points_.clear();
    for (const Vertex& v : points) {
      const double x = std::trunc(v[0]) + 0.5, y = std::trunc(v[1]) + 0.5;
      points_.push_back({x * sx_, (flipped_ ? y : CarRacingView::kWindowH - y) * sy_});
    }
    canvas_.fill_polygon(points_, color);
  }
  // A frame flips once, after the road and the car.
  void flip_vertical() override { flipped_ = true; }

 private:
  CoverageCanvas& canvas_;
  std::vector<CoverageCanvas::Point>& points_;
  double sx_, sy_;
  bool flipped_ = false;
};

}  // namespace

PygameRotation::PygameRotation(double angle) {
  constexpr double kTwoPi = 2. * std::numbers::pi;
  constexpr double kHalfPi = std::numbers::pi / 2.0;
  constexpr double kEpsilon = 1e-6;  // VECTOR_EPSILON
  angle = std::fmod(angle, kTwoPi);
  if (angle < 0) angle += kTwoPi;
  if (std::fmod(angle + kEpsilon, kHalfPi) < 2 * kEpsilon) {
    quarter_turns_ = static_cast<int>((angle + kEpsilon) / kHalfPi) % 4;  // 4: a whole turn
    return;
  }
  s_ = std::sin(angle);
  c_ = std::cos(angle);
}

Vec2d PygameRotation::operator()(const Vec2d& v) const {
  switch (quarter_turns_) {
    case 0: return v;
    case 1: return {-v[1], v[0]};
    case 2: return {-v[0], -v[1]};
    case 3: return {v[1], -v[0]};
    default: return {c_ * v[0] - s_ * v[1], s_ * v[0] + c_ * v[1]};
  }
}

CarRacingView::CarRacingView()
    : surface_(kWindowW, kWindowH), coverage_(static_cast<int>(kStateW), static_cast<int>(kStateH)) {
  points_.reserve(64);
  coverage_points_.reserve(64);
}

void CarRacingView::state_pixels(const CarRacingScene& scene, std::span<uint8_t> out) {
  CoveragePainter painter(coverage_, coverage_points_);
  draw(scene, false, painter);
  // smoothscale's fixed point truncates in each of its two passes (sums times a reciprocal
  // a hair below the true one): a uniform grey v comes out as v - 2 (1 and 0 as 0).
  coverage_.to_rgb(out, 2);
}

void CarRacingView::state_pixels_exact(const CarRacingScene& scene, std::span<uint8_t> out) {
  SurfacePainter painter(surface_);
  draw(scene, false, painter);
  surface_.smoothscale(static_cast<int>(kStateW), static_cast<int>(kStateH), out);
}

void CarRacingView::rgb_array(const CarRacingScene& scene, std::span<uint8_t> out) {
  SurfacePainter painter(surface_);
  draw(scene, true, painter);
  surface_.smoothscale(kVideoW, kVideoH, out);
}

void CarRacingView::draw(const CarRacingScene& scene, bool skid_marks, CarRacingPainter& painter) {
  painter.fill({0, 0, 0});  // a new pygame.Surface each frame
  const Car& car = *scene.car;
  const double angle = -double(car.hull()->GetAngle());
  // Animating first second zoom.
  const double zoom = 0.1 * G::kScale * std::max(1 - scene.t, 0.0) + kZoom * G::kScale * std::min(scene.t, 1.0);
  const b2Vec2 pos = car.hull()->GetPosition();
  const double scroll_x = -(double(pos.x)) * zoom;
  const double scroll_y = -(double(pos.y)) * zoom;
  const PygameRotation rotate(angle);
  const Vec2d t = rotate({scroll_x, scroll_y});
  const Vec2d translation = {kWindowW / 2 + t[0], kWindowH / 4 + t[1]};

  draw_road(scene, zoom, translation, rotate, painter);
  draw_car(car, zoom, translation, rotate, skid_marks, painter);
  painter.flip_vertical();
  draw_indicators(car, painter);
}

void CarRacingView::draw_road(const CarRacingScene& scene, double zoom, const Vec2d& translation,
                              const PygameRotation& rotate, CarRacingPainter& painter) {
  // Not Gymnasium's: a polygon whose first vertex lies farther from the car than the window's
  // farthest corner (781 pixels from where the car is drawn) plus the largest shape can have
  // no pixel in the window, and is passed over before its vertices are turned.
  const b2Vec2 car = scene.car->hull()->GetPosition();
  const double reach = (std::hypot(kWindowW / 2.0, kWindowH * 3.0 / 4.0) + 2.0) / zoom + kMaxShapeDim / (kZoom * G::kScale);
  auto out_of_sight = [&](const Vec2d& p) {
    const double dx = p[0] - double(car.x), dy = p[1] - double(car.y);
    return dx * dx + dy * dy > reach * reach;
  };
  // _draw_colored_polygon: rotate, scale, translate; skipped (with clip) unless a vertex lies
  // within MAX_SHAPE_DIM of the window; then gfxdraw.aapolygon and gfxdraw.filled_polygon.
  auto draw_colored = [&](std::span<const Vec2d> poly, Rgb8 color, bool clip) {
    if (clip && out_of_sight(poly[0])) return;
    points_.clear();
    bool near = !clip;
    for (const Vec2d& p : poly) {
      const Vec2d r = rotate(p);
      const Vec2d c = {r[0] * zoom + translation[0], r[1] * zoom + translation[1]};
      near = near || ((-kMaxShapeDim <= c[0] && c[0] <= kWindowW + kMaxShapeDim) &&
                      (-kMaxShapeDim <= c[1] && c[1] <= kWindowH + kMaxShapeDim));
      points_.push_back(c);
    }
    if (!near) return;
    painter.gfx_polygon(points_, color);
  };

  const double b = G::kPlayfield;
  const std::array<Vec2d, 4> field = {{{b, b}, {b, -b}, {-b, -b}, {-b, b}}};
  draw_colored(field, to_rgb8(scene.bg_color), false);

  // Grass patches: every other square of a 40 x 40 grid of GRASS_DIM.
  const double d = G::kGrassDim;
  const Rgb8 grass = to_rgb8(scene.grass_color);
  for (int x = -20; x < 20; x += 2) {
    for (int y = -20; y < 20; y += 2) {
      const std::array<Vec2d, 4> patch = {{{d * x + d, d * y + 0}, {d * x + 0, d * y + 0}, {d * x + 0, d * y + d}, {d * x + d, d * y + d}}};
      draw_colored(patch, grass, true);
    }
  }

  for (const RoadPolygon& poly : scene.track->road_poly) {
    const Rgbd& color = poly.tile >= 0 ? scene.tile_colors[static_cast<std::size_t>(poly.tile)] : poly.color;
    draw_colored(poly.vertices, to_rgb8(color), true);
  }
}

void CarRacingView::draw_car(const Car& car, double zoom, const Vec2d& translation, const PygameRotation& rotate,
                             bool skid_marks, CarRacingPainter& painter) {
  auto to_screen = [&](const Vec2d& world) {
    const Vec2d r = rotate(world);
    return PygameSurface::Vertex{r[0] * zoom + translation[0], r[1] * zoom + translation[1]};
  };
  if (skid_marks) {
    // pygame.draw.lines(width=2): drawn here as each segment's polygon two pixels wide.
    for (int i = 0; i < car.skid_mark_count(); ++i) {
      const SkidMark& mark = car.skid_mark(i);
      const Rgb8 color = mark.grass ? kMudColor : kWheelColor;
      for (int k = 0; k + 1 < mark.size; ++k) {
        const auto a = to_screen(mark.points[static_cast<std::size_t>(k)]);
        const auto c = to_screen(mark.points[static_cast<std::size_t>(k + 1)]);
        const double len = std::hypot(c[0] - a[0], c[1] - a[1]);
        if (len <= 0) continue;
        const double nx = -(c[1] - a[1]) / len, ny = (c[0] - a[0]) / len;
        const std::array<PygameSurface::Vertex, 4> quad = {{{a[0] - nx, a[1] - ny}, {c[0] - nx, c[1] - ny},
                                                            {c[0] + nx, c[1] + ny}, {a[0] + nx, a[1] + ny}}};
        painter.polygon(quad, color);
      }
    }
  }

  // drawlist = wheels + [hull]; each fixture's polygon, then a wheel's white stripe.
  auto draw_body = [&](const b2Body* body, Rgb8 color) {
    const b2Transform& xf = body->GetTransform();
    for (const b2Fixture* f = body->GetFixtureList(); f != nullptr; f = f->GetNext()) {
      const auto* shape = static_cast<const b2PolygonShape*>(f->GetShape());
      points_.clear();
      for (int i = 0; i < shape->m_count; ++i) {
        points_.push_back(to_screen(body_point(xf, shape->m_vertices[i].x, shape->m_vertices[i].y)));
      }
      painter.polygon(points_, color);
    }
  };
  for (const Car::Wheel& w : car.wheels()) {
    draw_body(w.body, kWheelColor);
    const double a1 = w.phase, a2 = w.phase + 1.2;  // radians
    const double s1 = std::sin(a1), s2 = std::sin(a2);
    double c1 = std::cos(a1), c2 = std::cos(a2);
    if (s1 > 0 && s2 > 0) continue;
    if (s1 > 0) c1 = np_sign(c1);
    if (s2 > 0) c2 = np_sign(c2);
    constexpr double kS = Car::kSize;
    const b2Transform& xf = w.body->GetTransform();
    const std::array<PygameSurface::Vertex, 4> white = {
        to_screen(body_point(xf, -Car::kWheelW * kS, +Car::kWheelR * c1 * kS)),
        to_screen(body_point(xf, +Car::kWheelW * kS, +Car::kWheelR * c1 * kS)),
        to_screen(body_point(xf, +Car::kWheelW * kS, +Car::kWheelR * c2 * kS)),
        to_screen(body_point(xf, -Car::kWheelW * kS, +Car::kWheelR * c2 * kS))};
    painter.polygon(white, kWheelWhite);
  }
  draw_body(car.hull(), kHullColor);
}

// _render_indicators(WINDOW_W, WINDOW_H), on the flipped surface.
void CarRacingView::draw_indicators(const Car& car, CarRacingPainter& painter) {
  const double W = kWindowW, H = kWindowH;
  const double s = W / 40.0, h = H / 40.0;
  const std::array<PygameSurface::Vertex, 4> bar = {{{W, H}, {W, H - 5 * h}, {0, H - 5 * h}, {0, H}}};
  painter.polygon(bar, {0, 0, 0});

  auto vertical_ind = [&](double place, double val) {
    return std::array<PygameSurface::Vertex, 4>{{{place * s, H - (h + h * val)}, {(place + 1) * s, H - (h + h * val)},
                                                  {(place + 1) * s, H - h}, {(place + 0) * s, H - h}}};
  };
  auto horiz_ind = [&](double place, double val) {
    return std::array<PygameSurface::Vertex, 4>{{{(place + 0) * s, H - 4 * h}, {(place + val) * s, H - 4 * h},
                                                  {(place + val) * s, H - 2 * h}, {(place + 0) * s, H - 2 * h}}};
  };
  auto render_if_min = [&](double value, const std::array<PygameSurface::Vertex, 4>& points, Rgb8 color) {
    if (std::abs(value) > 1e-4) painter.polygon(points, color);
  };

  const b2Vec2 v = car.hull()->GetLinearVelocity();
  const double true_speed = std::sqrt(double(v.x) * double(v.x) + double(v.y) * double(v.y));
  render_if_min(true_speed, vertical_ind(5, 0.02 * true_speed), {255, 255, 255});
  // ABS sensors
  const auto& w = car.wheels();
  render_if_min(w[0].omega, vertical_ind(7, 0.01 * w[0].omega), {0, 0, 255});
  render_if_min(w[1].omega, vertical_ind(8, 0.01 * w[1].omega), {0, 0, 255});
  render_if_min(w[2].omega, vertical_ind(9, 0.01 * w[2].omega), {51, 0, 255});
  render_if_min(w[3].omega, vertical_ind(10, 0.01 * w[3].omega), {51, 0, 255});
  const double steer = w[0].joint->GetJointAngle();
  render_if_min(steer, horiz_ind(20, -10.0 * steer), {0, 255, 0});
  const double gyro = car.hull()->GetAngularVelocity();
  render_if_min(gyro, horiz_ind(30, -0.8 * gyro), {255, 0, 0});
}

}  // namespace polyak
