// The coverage canvas: every pixel takes a polygon's colour in proportion to the exact share
// of its square the polygon covers, for polygons of any orientation, partly or wholly
// outside the canvas, composited in drawing order.
#include "actor/render/coverage_canvas.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <numbers>
#include <stdexcept>
#include <vector>

#include "common/rng.h"

namespace polyak {
namespace {

using P = CoverageCanvas::Point;

// The share of pixel (x, y) inside the convex polygon, by 256 x 256 point samples: the
// independent reference.
double sampled_coverage(const std::vector<P>& poly, int x, int y) {
  constexpr int kN = 256;
  int inside = 0;
  for (int i = 0; i < kN; ++i) {
    for (int j = 0; j < kN; ++j) {
      const double px = x + (i + 0.5) / kN, py = y + (j + 0.5) / kN;
      int sign = 0;
      bool in = true;
      for (std::size_t k = 0; k < poly.size() && in; ++k) {
        const P& a = poly[k];
        const P& b = poly[(k + 1) % poly.size()];
        const double cross = (b[0] - a[0]) * (py - a[1]) - (b[1] - a[1]) * (px - a[0]);
        const int s = cross > 0 ? 1 : (cross < 0 ? -1 : 0);
        if (s != 0 && sign != 0 && s != sign) in = false;
        if (s != 0) sign = s;
      }
      inside += in;
    }
  }
  return double(inside) / (kN * kN);
}

TEST(CoverageCanvasTest, ARectangleCoversEachPixelByItsOverlap) {
  CoverageCanvas canvas(4, 3);
  const std::vector<P> rect = {{0.5, 0.25}, {2.5, 0.25}, {2.5, 1.75}, {0.5, 1.75}};
  canvas.fill_polygon(rect, {200, 100, 40});
  const double expected[3][4] = {{0.375, 0.75, 0.375, 0}, {0.375, 0.75, 0.375, 0}, {0, 0, 0, 0}};
  for (int y = 0; y < 3; ++y) {
    for (int x = 0; x < 4; ++x) {
      EXPECT_NEAR(canvas.at(x, y)[0], 200 * expected[y][x], 1e-4) << x << ", " << y;
      EXPECT_NEAR(canvas.at(x, y)[1], 100 * expected[y][x], 1e-4) << x << ", " << y;
      EXPECT_NEAR(canvas.at(x, y)[2], 40 * expected[y][x], 1e-4) << x << ", " << y;
    }
  }
}

TEST(CoverageCanvasTest, RandomConvexPolygonsOfEitherOrientationMatchPointSampling) {
  Rng rng(3);
  for (int trial = 0; trial < 20; ++trial) {
    // A random quadrilateral around a random centre (convex: angles in order), sometimes
    // reaching past the canvas.
    const double cx = rng.uniform(-1, 9), cy = rng.uniform(-1, 7), r = rng.uniform(0.3, 4);
    std::vector<P> poly;
    for (int k = 0; k < 4; ++k) {
      const double a = (k + rng.uniform(0.1, 0.9)) * std::numbers::pi / 2;
      poly.push_back({cx + r * std::cos(a), cy + r * std::sin(a)});
    }
    if (trial % 2) std::reverse(poly.begin(), poly.end());
    CoverageCanvas canvas(8, 6);
    canvas.fill_polygon(poly, {255, 255, 255});
    for (int y = 0; y < 6; ++y) {
      for (int x = 0; x < 8; ++x) {
        ASSERT_NEAR(canvas.at(x, y)[0] / 255.0, sampled_coverage(poly, x, y), 5e-3)
            << "trial " << trial << " pixel " << x << ", " << y;
      }
    }
  }
}

TEST(CoverageCanvasTest, APolygonAcrossEverySideIsClippedToTheCanvas) {
  CoverageCanvas canvas(5, 5);
  // A diamond much bigger than the canvas, centred on it: covers every pixel but the
  // corners' cut-off parts.
  const std::vector<P> diamond = {{2.5, -2.0}, {7.0, 2.5}, {2.5, 7.0}, {-2.0, 2.5}};
  canvas.fill_polygon(diamond, {255, 0, 0});
  for (int y = 0; y < 5; ++y) {
    for (int x = 0; x < 5; ++x) {
      EXPECT_NEAR(canvas.at(x, y)[0] / 255.0, sampled_coverage(diamond, x, y), 5e-3) << x << ", " << y;
    }
  }
  EXPECT_NEAR(canvas.at(0, 0)[0] / 255.0, 0.875, 1e-4);  // x + y >= 0.5 cuts an eighth off the corner pixel
  // Wholly outside: nothing.
  CoverageCanvas other(5, 5);
  other.fill_polygon(std::vector<P>{{-3, -3}, {-1, -3}, {-1, -1}}, {255, 255, 255});
  other.fill_polygon(std::vector<P>{{6, 1}, {9, 1}, {9, 4}}, {255, 255, 255});
  for (int y = 0; y < 5; ++y) {
    for (int x = 0; x < 5; ++x) EXPECT_EQ(other.at(x, y)[0], 0.0f);
  }
}

TEST(CoverageCanvasTest, LaterPolygonsGoOverEarlierOnesInProportionToTheirCoverage) {
  CoverageCanvas canvas(2, 1);
  canvas.fill({10, 10, 10});
  canvas.fill_polygon(std::vector<P>{{0, 0}, {2, 0}, {2, 1}, {0, 1}}, {100, 0, 0});    // both pixels whole
  canvas.fill_polygon(std::vector<P>{{0, 0}, {0.25, 0}, {0.25, 1}, {0, 1}}, {0, 200, 0});  // a quarter of pixel 0
  EXPECT_NEAR(canvas.at(0, 0)[0], 75, 1e-4);
  EXPECT_NEAR(canvas.at(0, 0)[1], 50, 1e-4);
  EXPECT_NEAR(canvas.at(1, 0)[0], 100, 1e-4);
  std::vector<uint8_t> rgb(6);
  canvas.to_rgb(rgb);
  EXPECT_EQ(rgb, (std::vector<uint8_t>{75, 50, 0, 100, 0, 0}));
  std::vector<uint8_t> wrong(5);
  EXPECT_THROW(canvas.to_rgb(wrong), std::invalid_argument);
  EXPECT_THROW(CoverageCanvas(0, 3), std::invalid_argument);
}

TEST(CoverageCanvasTest, APolygonHoldingTheWholeCanvasIsABackgroundAndADegenerateOneNothing) {
  CoverageCanvas canvas(4, 4);
  canvas.fill({9, 9, 9});
  canvas.fill_polygon(std::vector<P>{{-10, -10}, {20, -10}, {20, 20}, {-10, 20}}, {50, 60, 70});
  canvas.fill_polygon(std::vector<P>{{2, 2}, {2, 2}, {2, 2}, {2, 2}}, {255, 255, 255});  // a point
  canvas.fill_polygon(std::vector<P>{{0, 0}, {1, 0}, {1, 0.5}, {0, 0.5}}, {250, 0, 0});  // half of pixel 0
  std::vector<uint8_t> rgb(48);
  canvas.to_rgb(rgb);
  EXPECT_EQ(rgb[0], 150);  // 50 + (250 - 50) / 2
  EXPECT_EQ(rgb[1], 30);
  for (std::size_t i = 3; i < rgb.size(); i += 3) {
    ASSERT_EQ(rgb[i], 50) << i;
    ASSERT_EQ(rgb[i + 1], 60) << i;
    ASSERT_EQ(rgb[i + 2], 70) << i;
  }
  canvas.fill({1, 2, 3});  // one colour everywhere, to bytes without drawing
  canvas.to_rgb(rgb, 2);
  EXPECT_EQ(rgb[45], 0);
  EXPECT_EQ(rgb[47], 1);
}

}  // namespace
}  // namespace polyak
