// GifWriter: frames come back pixel for pixel (exact palettes), a frame of many colours is
// reduced to 256 close ones, delays follow the frame interval without drifting, the file
// loops forever, and an unfinished file does not stay behind.
#include "actor/render/gif.h"

#include <gtest/gtest.h>

#include <cstdlib>
#include <filesystem>
#include <numeric>
#include <stdexcept>

#include "tests/support/fake_run.h"
#include "tests/support/gif_file.h"

namespace polyak {
namespace {
namespace fs = std::filesystem;
using test::GifFile;

std::vector<uint8_t> rgb_of(const Canvas& c) { return {c.pixels().begin(), c.pixels().end()}; }

TEST(GifWriterTest, FramesOfFewColoursComeBackPixelForPixelAndTheFileLoopsForever) {
  test::ScratchDir dir("gif-exact");
  const std::string path = (dir.path() / "a.gif").string();
  Canvas a(40, 30), b(40, 30);
  a.clear({255, 255, 255});
  a.fill_circle({20, 15}, 8, {204, 77, 77});
  b.clear({255, 255, 255});
  b.fill_polygon(std::vector<Point>{{0, 0}, {30, 0}, {30, 10}}, {10, 20, 30});
  b.fill_circle({5, 25}, 3, {0, 0, 0});
  {
    GifWriter gif(path, 40, 30, 0.05);
    gif.add_frame(a);
    gif.add_frame(b);
    gif.finish();
    EXPECT_EQ(gif.frames(), 2);
  }
  const GifFile read = GifFile::read(path);
  ASSERT_TRUE(read.ok) << read.error;
  EXPECT_EQ(read.width, 40);
  EXPECT_EQ(read.height, 30);
  ASSERT_EQ(read.frames.size(), 2u);
  EXPECT_EQ(read.frames[0], rgb_of(a));
  EXPECT_EQ(read.frames[1], rgb_of(b));
  EXPECT_EQ(read.palette_sizes[0], 2);  // white and red
  EXPECT_EQ(read.palette_sizes[1], 4);  // white, the triangle's, black: rounded up to 2^2
  EXPECT_EQ(read.delays_cs, (std::vector<int>{5, 5}));
  EXPECT_TRUE(read.loops_forever);
}

TEST(GifWriterTest, AFrameOfMoreThan256ColoursIsReducedToCloseOnes) {
  test::ScratchDir dir("gif-quantised");
  const std::string path = (dir.path() / "g.gif").string();
  Canvas c(64, 64);  // 4096 colours: a red-green gradient over a blue ramp
  for (int y = 0; y < 64; ++y) {
    for (int x = 0; x < 64; ++x) {
      c.fill_polygon(std::vector<Point>{{double(x), double(63 - y)}, {x + 1.0, double(63 - y)}, {x + 1.0, 64.0 - y}, {double(x), 64.0 - y}},
                     {uint8_t(4 * x), uint8_t(4 * y), uint8_t(2 * (x + y))});
    }
  }
  GifWriter gif(path, 64, 64, 0.1);
  gif.add_frame(c);
  gif.finish();
  const GifFile read = GifFile::read(path);
  ASSERT_TRUE(read.ok) << read.error;
  EXPECT_EQ(read.palette_sizes[0], 256);
  int worst = 0;
  double total = 0;
  for (size_t i = 0; i < read.frames[0].size(); ++i) {
    const int error = std::abs(int(read.frames[0][i]) - int(c.pixels()[i]));
    worst = std::max(worst, error);
    total += error;
  }
  const double mean = total / double(read.frames[0].size());
  // giflib's median cut works on 5-bit channels (truncated: ~3.5 off on average) and here
  // puts about 4 of those colours in each of its 256 boxes: measured 7.1 on average.
  EXPECT_LE(mean, 10.0) << "worst " << worst;
  EXPECT_GT(worst, 0);  // and it was reduced, not stored exactly
}

TEST(GifWriterTest, DelaysAreWholeCentisecondsThatAddUpToTheVideosDuration) {
  test::ScratchDir dir("gif-delays");
  const std::string path = (dir.path() / "d.gif").string();
  Canvas c(4, 4);
  GifWriter gif(path, 4, 4, 1.0 / 30);  // 3.33 cs per frame
  for (int i = 0; i < 30; ++i) gif.add_frame(c);
  gif.finish();
  const GifFile read = GifFile::read(path);
  ASSERT_TRUE(read.ok) << read.error;
  ASSERT_EQ(read.delays_cs.size(), 30u);
  for (int d : read.delays_cs) EXPECT_TRUE(d == 3 || d == 4) << d;
  EXPECT_EQ(std::accumulate(read.delays_cs.begin(), read.delays_cs.end(), 0), 100);  // one second
}

TEST(GifWriterTest, AnUnfinishedFileIsRemovedAndBadArgumentsAreRefused) {
  test::ScratchDir dir("gif-unfinished");
  const std::string path = (dir.path() / "u.gif").string();
  {
    GifWriter gif(path, 8, 8, 0.1);
    gif.add_frame(Canvas(8, 8));
    EXPECT_TRUE(fs::exists(path));
    EXPECT_THROW(gif.add_frame(Canvas(9, 8)), std::invalid_argument);
  }
  EXPECT_FALSE(fs::exists(path));
  EXPECT_THROW(GifWriter(path, 8, 8, 0), std::invalid_argument);
  try {
    GifWriter((dir.path() / "no" / "such" / "dir.gif").string(), 8, 8, 0.1);
    FAIL() << "created a GIF in a missing directory";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("dir.gif"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace polyak
