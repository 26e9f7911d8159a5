// The software canvas: which pixels each shape paints (centres inside, even-odd), the view
// transform, allocation-free drawing, and PNG files that libpng reads back pixel for pixel.
#include "actor/render/canvas.h"

#include <gtest/gtest.h>
#include <png.h>
#include <unistd.h>

#include <array>
#include <cmath>
#include <cstdint>
#include <filesystem>
#include <fstream>
#include <limits>
#include <numbers>
#include <stdexcept>
#include <string>
#include <vector>

#include "tests/support/allocation_counter.h"

namespace polyak {
namespace {

namespace fs = std::filesystem;

constexpr Rgb kBlack{0, 0, 0};
constexpr Rgb kWhite{255, 255, 255};
constexpr Rgb kRed{255, 0, 0};
constexpr Rgb kBlue{0, 0, 255};

// Pixels of `canvas` equal to `color`.
int count(const Canvas& canvas, Rgb color) {
  int n = 0;
  for (int y = 0; y < canvas.height(); ++y) {
    for (int x = 0; x < canvas.width(); ++x) n += canvas.at(x, y) == color;
  }
  return n;
}

// Pixels painted `color` in the column x (or the row y).
int count_in_column(const Canvas& canvas, int x, Rgb color) {
  int n = 0;
  for (int y = 0; y < canvas.height(); ++y) n += canvas.at(x, y) == color;
  return n;
}
int count_in_row(const Canvas& canvas, int y, Rgb color) {
  int n = 0;
  for (int x = 0; x < canvas.width(); ++x) n += canvas.at(x, y) == color;
  return n;
}

fs::path temp_path(const std::string& name) {
  return fs::temp_directory_path() / ("polyak-canvas-" + std::to_string(getpid()) + "-" + name);
}

TEST(CanvasTest, StartsBlackAndClearPaintsEveryPixel) {
  Canvas canvas(7, 5);
  EXPECT_EQ(canvas.pixels().size(), 7u * 5u * 3u);
  EXPECT_EQ(count(canvas, kBlack), 35);
  canvas.clear({1, 2, 3});
  EXPECT_EQ(count(canvas, Rgb{1, 2, 3}), 35);  // all of them
  EXPECT_EQ(canvas.pixels()[0], 1);             // R, G, B of the top-left pixel
  EXPECT_EQ(canvas.pixels()[1], 2);
  EXPECT_EQ(canvas.pixels()[2], 3);
}

TEST(CanvasTest, RefusesBadSizesViewsAndPixels) {
  EXPECT_THROW(Canvas(0, 10), std::invalid_argument);
  EXPECT_THROW(Canvas(10, -1), std::invalid_argument);
  EXPECT_THROW(Canvas(20000, 10), std::invalid_argument);
  Canvas canvas(4, 3);
  EXPECT_THROW(canvas.set_view(0, 0, 0), std::invalid_argument);
  EXPECT_THROW(canvas.set_view(0, 0, -1), std::invalid_argument);
  EXPECT_THROW(canvas.set_view(std::nan(""), 0, 1), std::invalid_argument);
  EXPECT_THROW(canvas.at(4, 0), std::out_of_range);
  EXPECT_THROW(canvas.at(0, -1), std::out_of_range);
}

// Identity view: world units are pixels, world (0, 0) is the bottom-left corner, y up.
TEST(CanvasTest, AxisAlignedRectangleCoversExactlyThePixelsInside) {
  Canvas canvas(10, 10);
  const std::array<Point, 4> rect{Point{2, 3}, Point{7, 3}, Point{7, 9}, Point{2, 9}};
  canvas.fill_polygon(rect, kRed);
  // World x in [2, 7) -> columns 2..6; world y in [3, 9) -> pixel rows 10-9 = 1 .. 10-3-1 = 6.
  for (int y = 0; y < 10; ++y) {
    for (int x = 0; x < 10; ++x) {
      const bool inside = x >= 2 && x <= 6 && y >= 1 && y <= 6;
      EXPECT_EQ(canvas.at(x, y) == kRed, inside) << "pixel " << x << "," << y;
    }
  }
  EXPECT_EQ(count(canvas, kRed), 5 * 6);
}

TEST(CanvasTest, ViewMapsTheWorldRectangleWithYUp) {
  Canvas canvas(40, 30);
  canvas.set_view(-1, -1, 10);  // world x in [-1, 3), y in [-1, 2)
  // The world square [0, 1] x [1, 1.5]: columns 10..19; y = 1.5 -> row 30 - 25 = 5,
  // y = 1 -> row 30 - 20 = 10, so rows 5..9, near the top of the canvas.
  const std::array<Point, 4> rect{Point{0, 1}, Point{1, 1}, Point{1, 1.5}, Point{0, 1.5}};
  canvas.fill_polygon(rect, kRed);
  EXPECT_EQ(count(canvas, kRed), 10 * 5);
  EXPECT_EQ(canvas.at(10, 5), kRed);    // top-left pixel of the square
  EXPECT_EQ(canvas.at(19, 9), kRed);    // bottom-right pixel
  EXPECT_EQ(canvas.at(9, 5), kBlack);   // left of it
  EXPECT_EQ(canvas.at(10, 10), kBlack); // below it
  EXPECT_EQ(canvas.at(10, 4), kBlack);  // above it
  EXPECT_DOUBLE_EQ(canvas.scale(), 10);
}

TEST(CanvasTest, TriangleCoversThePixelsWhoseCentresAreInside) {
  Canvas canvas(20, 20);
  const Point a{0.2, 0.3}, b{17.7, 2.1}, c{5.3, 15.9};  // no pixel centre on an edge
  const std::array<Point, 3> triangle{a, b, c};
  canvas.fill_polygon(triangle, kRed);
  const auto side = [](Point p, Point q, Point r) {
    return (q[0] - p[0]) * (r[1] - p[1]) - (q[1] - p[1]) * (r[0] - p[0]);
  };
  int expected = 0;
  for (int y = 0; y < 20; ++y) {
    for (int x = 0; x < 20; ++x) {
      const Point centre{x + 0.5, 20 - (y + 0.5)};  // in world coordinates
      const bool inside = side(a, b, centre) > 0 && side(b, c, centre) > 0 && side(c, a, centre) > 0;
      expected += inside;
      EXPECT_EQ(canvas.at(x, y) == kRed, inside) << "pixel " << x << "," << y;
    }
  }
  EXPECT_GT(expected, 100);  // the triangle's area is ~136
}

TEST(CanvasTest, PolygonsSharingAnEdgePaintItsPixelsOnce) {
  // The two halves of the square [1, 9]^2, split along a diagonal full of pixel centres.
  const std::array<Point, 3> lower{Point{1, 1}, Point{9, 1}, Point{9, 9}};
  const std::array<Point, 3> upper{Point{1, 1}, Point{9, 9}, Point{1, 9}};
  Canvas first(10, 10), second(10, 10);
  first.fill_polygon(lower, kRed);
  second.fill_polygon(upper, kRed);
  int both = 0, either = 0;
  for (int y = 0; y < 10; ++y) {
    for (int x = 0; x < 10; ++x) {
      const bool l = first.at(x, y) == kRed, u = second.at(x, y) == kRed;
      both += l && u;
      either += l || u;
    }
  }
  EXPECT_EQ(both, 0);       // no pixel painted by both
  EXPECT_EQ(either, 8 * 8); // and none left out
}

TEST(CanvasTest, EvenOddLeavesTheCentreOfAPentagramUnpainted) {
  Canvas canvas(100, 100);
  std::array<Point, 5> star;
  for (int i = 0; i < 5; ++i) {
    const double angle = std::numbers::pi / 2 + i * 4 * std::numbers::pi / 5;  // every 2nd vertex
    star[i] = {50 + 45 * std::cos(angle), 50 + 45 * std::sin(angle)};
  }
  canvas.fill_polygon(star, kRed);
  EXPECT_EQ(canvas.at(50, 50), kBlack);  // the inner pentagon is crossed twice: outside
  EXPECT_EQ(canvas.at(50, 12), kRed);    // the top point
  EXPECT_EQ(canvas.at(50, 98), kBlack);  // below the star
}

TEST(CanvasTest, EvenOddMakesAHoleOfAnInnerContourReachedThroughASlit) {
  Canvas canvas(10, 10);
  // Outer square [0, 10]^2, in along y = 0 to the inner square [3, 7]^2, around it and back.
  const std::array<Point, 10> ring{Point{0, 0},  Point{10, 0}, Point{10, 10}, Point{0, 10}, Point{0, 0},
                                   Point{3, 3}, Point{3, 7},   Point{7, 7},   Point{7, 3},  Point{3, 3}};
  canvas.fill_polygon(ring, kRed);
  EXPECT_EQ(count(canvas, kRed), 100 - 16);  // all but the 4x4 hole
  EXPECT_EQ(canvas.at(5, 5), kBlack);
  EXPECT_EQ(canvas.at(1, 1), kRed);
}

TEST(CanvasTest, ShapesAreClippedToTheCanvas) {
  Canvas canvas(8, 6);
  const std::array<Point, 3> huge{Point{-1e12, -1e12}, Point{1e12, -1e12}, Point{0, 1e12}};
  canvas.fill_polygon(huge, kRed);
  EXPECT_EQ(count(canvas, kRed), 48);  // every pixel, and no write outside
  const std::array<Point, 3> away{Point{100, 100}, Point{120, 100}, Point{110, 120}};
  canvas.fill_polygon(away, kBlue);
  canvas.fill_circle({-50, 3}, 10, kBlue);
  EXPECT_EQ(count(canvas, kBlue), 0);
  const double nan = std::numeric_limits<double>::quiet_NaN();
  const std::array<Point, 3> broken{Point{0, 0}, Point{nan, 5}, Point{8, 0}};
  canvas.fill_polygon(broken, kBlue);
  canvas.draw_line({0, 0}, {nan, 1}, kBlue, 3);
  EXPECT_EQ(count(canvas, kBlue), 0);  // a non-finite coordinate draws nothing
}

TEST(CanvasTest, CircleAreaIsCloseToPiRSquared) {
  Canvas canvas(100, 100);
  canvas.set_view(0, 0, 2);            // 2 pixels per world unit
  canvas.fill_circle({25, 25}, 15, kRed);  // radius 30 pixels at the canvas centre
  const double area = std::numbers::pi * 30 * 30;
  EXPECT_NEAR(count(canvas, kRed), area, 0.01 * area);
  EXPECT_EQ(canvas.at(50, 50), kRed);
  EXPECT_EQ(canvas.at(50, 20), kRed);    // 29.5 above the centre
  EXPECT_EQ(canvas.at(50, 19), kBlack);  // 30.5 above
  EXPECT_EQ(count_in_row(canvas, 50, kRed), 60);  // a diameter
}

TEST(CanvasTest, LinesAreAsThickAsAsked) {
  Canvas canvas(100, 50);
  canvas.draw_line({10, 25}, {90, 25}, kRed, 6);  // horizontal, 6 pixels: rows 22..27
  EXPECT_EQ(count_in_column(canvas, 50, kRed), 6);
  EXPECT_EQ(canvas.at(50, 22), kRed);
  EXPECT_EQ(canvas.at(50, 27), kRed);
  // Round caps: the line reaches 3 pixels beyond its ends, at its centre line.
  EXPECT_EQ(canvas.at(7, 24), kRed);
  EXPECT_EQ(canvas.at(6, 24), kBlack);
  EXPECT_EQ(canvas.at(92, 24), kRed);
  EXPECT_EQ(canvas.at(93, 24), kBlack);

  canvas.clear(kBlack);
  canvas.draw_line({40, 5}, {40, 45}, kBlue, 3);  // vertical, 3 pixels: columns 38..40
  EXPECT_EQ(count_in_row(canvas, 25, kBlue), 3);
  EXPECT_EQ(canvas.at(38, 25), kBlue);
  EXPECT_EQ(canvas.at(40, 25), kBlue);

  canvas.clear(kBlack);
  canvas.draw_line({0, 0}, {100, 50}, kBlue, 0.1);  // thinner than 1 counts as 1 pixel
  for (int x = 0; x < 100; ++x) EXPECT_GE(count_in_column(canvas, x, kBlue), 1) << "column " << x;
  for (int x = 0; x < 100; ++x) EXPECT_LE(count_in_column(canvas, x, kBlue), 2) << "column " << x;
}

TEST(CanvasTest, PolylineDrawsEverySegmentAndLeavesItOpen) {
  Canvas canvas(50, 50);
  const std::array<Point, 3> path{Point{10, 10}, Point{40, 10}, Point{40, 40}};
  canvas.draw_polyline(path, kRed, 2);
  EXPECT_EQ(canvas.at(25, 39), kRed);  // on the first segment (world y 10 -> rows 39, 40)
  EXPECT_EQ(canvas.at(39, 25), kRed);  // on the second (world x 40 -> columns 39, 40)
  EXPECT_EQ(canvas.at(25, 25), kBlack);  // on the closing diagonal, which is not drawn
  const std::array<Point, 1> dot{Point{5, 45}};
  canvas.draw_polyline(dot, kBlue, 3);
  EXPECT_EQ(canvas.at(5, 5), kBlue);  // a single point is a dot
}

TEST(CanvasTest, DrawingAllocatesNothing) {
  Canvas canvas(200, 100);
  canvas.set_view(-1, -1, 50);
  std::vector<Point> polygon(Canvas::kReservedVertices);
  for (int i = 0; i < Canvas::kReservedVertices; ++i) {
    const double angle = 2 * std::numbers::pi * i / Canvas::kReservedVertices;
    polygon[i] = {0.5 + 0.8 * std::cos(angle), 0.5 + 0.8 * std::sin(angle)};
  }
  AllocationCounter counter;
  canvas.clear(kWhite);
  canvas.fill_polygon(polygon, kRed);
  canvas.fill_circle({1, 0}, 0.3, kBlue);
  canvas.draw_line({-1, -1}, {3, 1}, kBlack, 4);
  canvas.draw_polyline(std::span<const Point>(polygon).first(100), kBlack, 2);
  EXPECT_EQ(counter.count(), 0);
}

TEST(CanvasTest, IsDeterministic) {
  const auto draw = [] {
    Canvas canvas(64, 48);
    canvas.set_view(-0.3, -0.2, 37.7);
    canvas.clear(kWhite);
    const std::array<Point, 4> quad{Point{0.1, 0.05}, Point{1.3, 0.2}, Point{1.1, 1.0}, Point{0.2, 0.9}};
    canvas.fill_polygon(quad, kRed);
    canvas.fill_circle({0.7, 0.5}, 0.21, kBlue);
    canvas.draw_line({0, 0}, {1.4, 1.1}, kBlack, 2.5);
    return std::vector<uint8_t>(canvas.pixels().begin(), canvas.pixels().end());
  };
  EXPECT_EQ(draw(), draw());
}

// Reads an 8-bit RGB PNG with libpng's simplified API; fails the test on any error.
std::vector<uint8_t> read_png(const fs::path& path, int* width, int* height) {
  png_image image{};
  image.version = PNG_IMAGE_VERSION;
  if (!png_image_begin_read_from_file(&image, path.c_str())) {
    ADD_FAILURE() << "libpng cannot read " << path << ": " << image.message;
    return {};
  }
  image.format = PNG_FORMAT_RGB;
  std::vector<uint8_t> pixels(PNG_IMAGE_SIZE(image));
  if (!png_image_finish_read(&image, nullptr, pixels.data(), 0, nullptr)) {
    ADD_FAILURE() << "libpng cannot decode " << path << ": " << image.message;
    return {};
  }
  *width = static_cast<int>(image.width);
  *height = static_cast<int>(image.height);
  return pixels;
}

TEST(WritePngTest, WritesAn8BitRgbPngThatReadsBackPixelForPixel) {
  Canvas canvas(37, 23);  // odd sizes: no row padding hides a stride bug
  canvas.clear({10, 20, 30});
  canvas.set_view(0, 0, 1);
  const std::array<Point, 3> triangle{Point{2, 2}, Point{30, 5}, Point{12, 21}};
  canvas.fill_polygon(triangle, {200, 100, 50});
  canvas.fill_circle({30, 18}, 4, {1, 255, 128});
  const fs::path path = temp_path("roundtrip.png");
  write_png(canvas, path);

  std::ifstream in(path, std::ios::binary);
  std::array<unsigned char, 26> head{};
  in.read(reinterpret_cast<char*>(head.data()), head.size());
  ASSERT_TRUE(in);
  const std::array<unsigned char, 8> signature{0x89, 'P', 'N', 'G', '\r', '\n', 0x1a, '\n'};
  EXPECT_TRUE(std::equal(signature.begin(), signature.end(), head.begin()));
  EXPECT_EQ(std::string(head.begin() + 12, head.begin() + 16), "IHDR");
  EXPECT_EQ(head[24], 8);  // bit depth
  EXPECT_EQ(head[25], 2);  // colour type 2: truecolour RGB, no alpha

  int width = 0, height = 0;
  const std::vector<uint8_t> pixels = read_png(path, &width, &height);
  fs::remove(path);
  EXPECT_EQ(width, 37);
  EXPECT_EQ(height, 23);
  ASSERT_EQ(pixels.size(), canvas.pixels().size());
  EXPECT_TRUE(std::equal(pixels.begin(), pixels.end(), canvas.pixels().begin()));
}

TEST(WritePngTest, AnUnwritablePathThrowsNamingIt) {
  Canvas canvas(4, 4);
  const std::string path = "/nonexistent-polyak-dir/frame.png";
  try {
    write_png(canvas, path);
    FAIL() << "no exception";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find(path), std::string::npos) << e.what();
  }
  const fs::path dir = temp_path("a-directory");
  fs::create_directories(dir);
  EXPECT_THROW(write_png(canvas, dir.string()), std::runtime_error);
  fs::remove(dir);
}

// A full disk makes libpng's own write fail mid-image: its error callback must come back
// through setjmp as an exception naming the path, not abort the process.
TEST(WritePngTest, AWriteErrorInsideLibpngThrowsNamingThePath) {
  if (!fs::exists("/dev/full")) GTEST_SKIP() << "no /dev/full";
  Canvas canvas(400, 400);
  uint32_t state = 12345;  // noise that deflate cannot squeeze below stdio's buffer
  const auto next = [&] { return state = state * 1664525u + 1013904223u; };
  for (int i = 0; i < 4000; ++i) {
    const Point centre{static_cast<double>(next() % 400), static_cast<double>(next() % 400)};
    const uint32_t c = next();
    canvas.fill_circle(centre, 3, {uint8_t(c >> 8), uint8_t(c >> 16), uint8_t(c >> 24)});
  }
  try {
    write_png(canvas, "/dev/full");
    FAIL() << "no exception";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("cannot write /dev/full"), std::string::npos) << e.what();
  }
  EXPECT_TRUE(fs::exists("/dev/full"));  // a failed write removes only regular files
}

}  // namespace
}  // namespace polyak
