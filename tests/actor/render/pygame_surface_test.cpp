// PygameSurface against pygame 2.6.1 itself: random polygons drawn by gfxdraw (anti-aliased
// outline + fill) and draw.polygon, flips, and smoothscale to CarRacing's two sizes, equal
// bit for bit (tests/data/pygame_draws.csv, made by tests/actor/render/pygame_draws.py).
#include "actor/render/pygame_surface.h"

#include <gtest/gtest.h>

#include <cstdint>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

namespace polyak {
namespace {

uint64_t fnv1a(const uint8_t* data, std::size_t n, uint64_t h = 0xCBF29CE484222325ull) {
  for (std::size_t i = 0; i < n; ++i) {
    h ^= data[i];
    h *= 0x100000001B3ull;
  }
  return h;
}

std::vector<std::string> split(const std::string& line) {
  std::vector<std::string> out;
  std::stringstream ss(line);
  std::string cell;
  while (std::getline(ss, cell, ',')) out.push_back(cell);
  return out;
}

std::string hex(uint64_t v) {
  char buf[17];
  std::snprintf(buf, sizeof buf, "%016llx", static_cast<unsigned long long>(v));
  return buf;
}

uint64_t scaled_hash(const PygameSurface& s, int w, int h) {
  std::vector<uint8_t> rgb(static_cast<std::size_t>(w * h * 3));
  s.smoothscale(w, h, rgb);
  return fnv1a(rgb.data(), rgb.size());
}

TEST(PygameSurfaceTest, DrawsAndScalesRandomPolygonsAsPygameDoes) {
  std::ifstream in(std::string(POLYAK_TEST_DATA_DIR) + "/pygame_draws.csv");
  ASSERT_TRUE(in) << "tests/data/pygame_draws.csv";
  PygameSurface s(1000, 800);
  int cases = 0, polygons = 0;
  std::string line;
  while (std::getline(in, line)) {
    const std::vector<std::string> f = split(line);
    ASSERT_GE(f.size(), 5u) << line;
    const std::string& op = f[1];
    SCOPED_TRACE("case " + f[0]);
    if (op == "expect") {
      ASSERT_EQ(f.size(), 8u);
      const auto data = s.data();
      EXPECT_EQ(hex(fnv1a(reinterpret_cast<const uint8_t*>(data.data()), data.size() * 4)), f[5]) << "surface";
      EXPECT_EQ(hex(scaled_hash(s, 96, 96)), f[6]) << "smoothscale to 96 x 96";
      EXPECT_EQ(hex(scaled_hash(s, 600, 400)), f[7]) << "smoothscale to 600 x 400";
      s = PygameSurface(1000, 800);
      ++cases;
      continue;
    }
    if (op == "flip") {
      s.flip_vertical();
      continue;
    }
    const Rgb8 color{uint8_t(std::stoi(f[2])), uint8_t(std::stoi(f[3])), uint8_t(std::stoi(f[4]))};
    std::vector<PygameSurface::Vertex> pts;
    for (std::size_t i = 5; i + 1 < f.size(); i += 2) pts.push_back({std::stod(f[i]), std::stod(f[i + 1])});
    if (op == "gfx") {
      s.gfx_aapolygon(pts, color);
      s.gfx_filled_polygon(pts, color);
    } else {
      ASSERT_EQ(op, "draw");
      s.draw_polygon(pts, color);
    }
    ++polygons;
  }
  EXPECT_EQ(cases, 12);
  EXPECT_GT(polygons, 400);
}

TEST(PygameSurfaceTest, BlendsAnAntiAliasedPixelWithSdlGfxsIntegerFormula) {
  PygameSurface s(4, 4);
  s.fill({200, 10, 100});
  // 100 -> 10 at alpha 128: 200 + floor((10 - 200) * 128 / 256) = 105; the unsigned wrap of
  // the negative difference floors towards minus infinity.
  s.gfx_pixel(1, 1, {10, 20, 100}, 128);
  EXPECT_EQ(s.at(1, 1), (Rgb8{105, 15, 100}));
  s.gfx_pixel(2, 2, {0, 0, 0}, 255);  // alpha 255 writes
  EXPECT_EQ(s.at(2, 2), (Rgb8{0, 0, 0}));
  s.gfx_pixel(7, 1, {0, 0, 0}, 255);  // outside: clipped, nothing written
  EXPECT_EQ(s.at(3, 1), (Rgb8{200, 10, 100}));
}

TEST(PygameSurfaceTest, RefusesToGrowOnSmoothscale) {
  PygameSurface s(10, 10);
  std::vector<uint8_t> out(20 * 5 * 3);
  EXPECT_THROW(s.smoothscale(20, 5, out), std::invalid_argument);
  std::vector<uint8_t> small(3);
  EXPECT_THROW(s.smoothscale(5, 5, small), std::invalid_argument);
}

}  // namespace
}  // namespace polyak
