// `polyak plot RUN_DIR...`: a PNG that libpng decodes, of the size asked of gnuplot and not
// blank; RUN_DIR/learning_curve.png by default for one run, --out required for several;
// bad inputs and a missing gnuplot are named.
#include <gtest/gtest.h>
#include <png.h>

#include <filesystem>
#include <fstream>
#include <set>
#include <string>
#include <vector>

#include "tests/support/fake_run.h"

namespace polyak {
namespace {
namespace fs = std::filesystem;
using test::run_polyak;

struct Png {
  bool ok = false;
  int width = 0, height = 0;
  size_t colours = 0;  // distinct RGB values
};

Png read_png(const fs::path& path) {
  Png out;
  png_image image{};
  image.version = PNG_IMAGE_VERSION;
  if (!png_image_begin_read_from_file(&image, path.c_str())) return out;
  image.format = PNG_FORMAT_RGB;
  std::vector<png_byte> pixels(PNG_IMAGE_SIZE(image));
  if (!png_image_finish_read(&image, nullptr, pixels.data(), 0, nullptr)) return out;
  std::set<uint32_t> colours;
  for (size_t p = 0; p + 2 < pixels.size(); p += 3) colours.insert(uint32_t(pixels[p]) << 16 | pixels[p + 1] << 8 | pixels[p + 2]);
  return {true, int(image.width), int(image.height), colours.size()};
}

class PlotCliTest : public ::testing::Test {
 protected:
  PlotCliTest() : scratch_("plot-cli") {}
  // A run whose evaluations rise from `start` by `slope` per 1000 env steps.
  fs::path make_run(const std::string& name, double start, double slope, int rows = 6) const {
    const fs::path dir = scratch_.path() / name;
    fs::create_directories(dir);
    std::ofstream out(dir / "eval.csv");
    out << "env_steps,updates,wall_s,policy_version,return_mean,return_std,episodes\n";
    for (int i = 1; i <= rows; ++i) {
      out << 1000 * i << "," << 500 * i << "," << 2.5 * i << "," << 50 * i << "," << start + slope * i << "," << 40.0 / i << ",10\n";
    }
    return dir;
  }
  test::ScratchDir scratch_;
};

TEST_F(PlotCliTest, OneRunIsDrawnIntoItsDirectoryByDefault) {
  const auto run = make_run("solo", -1500, 200);
  const auto out = run_polyak("plot " + run.string());
  ASSERT_EQ(out.status, 0) << out.text;
  const Png png = read_png(run / "learning_curve.png");
  ASSERT_TRUE(png.ok) << out.text;
  EXPECT_EQ(png.width, 1000);
  EXPECT_EQ(png.height, 600);
  EXPECT_GT(png.colours, 2u) << "a blank image";
}

TEST_F(PlotCliTest, SeveralRunsNeedOutAndDrawTheirMeanOnWallTimeToo) {
  const auto a = make_run("seed0", -1500, 200);
  const auto b = make_run("seed1", -1400, 150, 5);
  EXPECT_EQ(run_polyak("plot " + a.string() + " " + b.string()).status, 2);
  const fs::path png = scratch_.path() / "both.png";
  for (const char* x : {"env_steps", "wall_s"}) {
    fs::remove(png);
    const auto out = run_polyak("plot " + a.string() + " " + b.string() + " --x " + x + " --out " + png.string());
    ASSERT_EQ(out.status, 0) << out.text;
    const Png read = read_png(png);
    ASSERT_TRUE(read.ok) << x;
    EXPECT_GT(read.colours, 2u) << x;
  }
  EXPECT_EQ(run_polyak("plot " + a.string() + " --x updates").status, 2);
}

// Runs of different configurations: each its own line, without the grey band and the mean.
TEST_F(PlotCliTest, NoMeanDrawsOnlyTheRunsOwnLines) {
  const auto a = make_run("td3", -1500, 200);
  const auto b = make_run("sac", -1400, 150, 5);
  const fs::path with = scratch_.path() / "with.png", without = scratch_.path() / "without.png";
  ASSERT_EQ(run_polyak("plot " + a.string() + " " + b.string() + " --out " + with.string()).status, 0);
  const auto out = run_polyak("plot " + a.string() + " " + b.string() + " --no-mean --out " + without.string());
  ASSERT_EQ(out.status, 0) << out.text;
  const Png band = read_png(with), lines = read_png(without);
  ASSERT_TRUE(band.ok && lines.ok);
  EXPECT_LT(lines.colours, band.colours);  // no translucent grey blended under the lines
}

TEST_F(PlotCliTest, AMissingRunOrEvalCsvIsAUsageErrorNamingIt) {
  const fs::path missing = scratch_.path() / "no-such-run";
  auto out = run_polyak("plot " + missing.string());
  EXPECT_EQ(out.status, 2) << out.text;
  EXPECT_NE(out.text.find(missing.string()), std::string::npos) << out.text;
  const fs::path empty = scratch_.path() / "not-evaluated";
  fs::create_directories(empty);
  out = run_polyak("plot " + empty.string());
  EXPECT_EQ(out.status, 2) << out.text;
  EXPECT_NE(out.text.find((empty / "eval.csv").string()), std::string::npos) << out.text;
}

TEST_F(PlotCliTest, AMalformedRowFailsNamingTheFileAndLine) {
  const auto run = make_run("broken", -1500, 200);
  std::ofstream(run / "eval.csv", std::ios::app) << "7000,3500,17.5,350,-100\n";
  const auto out = run_polyak("plot " + run.string());
  EXPECT_EQ(out.status, 1) << out.text;
  EXPECT_NE(out.text.find((run / "eval.csv").string() + ":8"), std::string::npos) << out.text;
  EXPECT_FALSE(fs::exists(run / "learning_curve.png"));
}

TEST_F(PlotCliTest, WithoutGnuplotItSaysWhatToInstall) {
  const auto run = make_run("solo", -1500, 200);
  const auto out = run_polyak("plot " + run.string(), "PATH=" + scratch_.path().string());
  EXPECT_EQ(out.status, 1) << out.text;
  EXPECT_NE(out.text.find("gnuplot-nox"), std::string::npos) << out.text;
}

}  // namespace
}  // namespace polyak
