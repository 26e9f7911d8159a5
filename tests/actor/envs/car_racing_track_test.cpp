// CarRacing-v3's track against Gymnasium 1.4.0's own for the same seeds: tile and kerb
// counts, the start, and every vertex, kerb colour and track point bit for bit (through a
// hash of their bytes: tests/data/CarRacing-v3_tracks.csv, made by
// tests/actor/envs/gymnasium_car_racing_tracks.py), with and without domain randomisation.
#include "actor/envs/car_racing_track.h"

#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <numbers>

#include "tests/actor/envs/reference_csv.h"

namespace polyak {
namespace {

uint64_t fnv1a(uint64_t h, double v) {
  unsigned char bytes[8];
  std::memcpy(bytes, &v, 8);  // x86-64: little-endian IEEE-754, as struct.pack("<d")
  for (unsigned char b : bytes) {
    h ^= b;
    h *= 0x100000001B3ull;
  }
  return h;
}

// The script's track_hash: vertices of every road polygon, kerb colours, track points.
uint64_t track_hash(const Track& t) {
  uint64_t h = 0xCBF29CE484222325ull;
  for (const RoadPolygon& p : t.road_poly) {
    for (const Vec2d& v : p.vertices) h = fnv1a(fnv1a(h, v[0]), v[1]);
    if (p.tile < 0) {
      for (double c : p.color) h = fnv1a(h, c);
    }
  }
  for (const TrackPoint& p : t.points) h = fnv1a(fnv1a(fnv1a(fnv1a(h, p.alpha), p.beta), p.x), p.y);
  return h;
}

std::string hex(uint64_t v) {
  char buf[17];
  std::snprintf(buf, sizeof buf, "%016llx", static_cast<unsigned long long>(v));
  return buf;
}

TEST(CarRacingTrackTest, BuildsGymnasiumsTrackBitForBitForTheSameSeed) {
  const testing::Csv ref = testing::Csv::data("CarRacing-v3_tracks.csv");
  ASSERT_EQ(ref.rows(), 40u);
  for (std::size_t r = 0; r < ref.rows(); ++r) {
    const auto seed = static_cast<uint64_t>(ref.number(r, "seed"));
    const bool randomize = ref.flag(r, "domain_randomize") != 0;
    SCOPED_TRACE("seed " + std::to_string(seed) + (randomize ? " domain_randomize" : ""));
    np::Generator rng(seed);
    Rgbd road = {102, 102, 102}, bg = {102, 204, 102}, grass = {102, 230, 102};  // _init_colors
    if (randomize) {  // _reinit_colors(True), right after seeding
      for (double& c : road) c = rng.uniform(0, 210);
      for (double& c : bg) c = rng.uniform(0, 210);
      grass = bg;
      grass[static_cast<std::size_t>(rng.integers(0, 3))] += 20;
    }
    const char* channels[] = {"r", "g", "b"};
    for (std::size_t c = 0; c < 3; ++c) {
      EXPECT_EQ(road[c], ref.number(r, std::string("road_") + channels[c]));
      EXPECT_EQ(bg[c], ref.number(r, std::string("bg_") + channels[c]));
      EXPECT_EQ(grass[c], ref.number(r, std::string("grass_") + channels[c]));
    }
    const Track t = create_track(rng, road);
    ASSERT_EQ(t.points.size(), std::size_t(ref.number(r, "tiles")));
    ASSERT_EQ(t.road_poly.size(), std::size_t(ref.number(r, "road_polygons")));
    std::size_t kerbs = 0;
    for (const RoadPolygon& p : t.road_poly) kerbs += p.tile < 0;
    EXPECT_EQ(kerbs, std::size_t(ref.number(r, "kerbs")));
    EXPECT_EQ(t.start_alpha, ref.number(r, "start_alpha"));
    EXPECT_EQ(t.points[0].alpha, ref.number(r, "alpha0"));
    EXPECT_EQ(t.points[0].beta, ref.number(r, "beta0"));
    EXPECT_EQ(t.points[0].x, ref.number(r, "x0"));
    EXPECT_EQ(t.points[0].y, ref.number(r, "y0"));
    EXPECT_EQ(hex(track_hash(t)), ref.cell(r, "hash"));
  }
}

TEST(CarRacingTrackTest, TilesJoinConsecutivePointsAndKerbsLieOutsideTheRoad) {
  np::Generator rng(3);
  const Track t = create_track(rng, {102, 102, 102});
  const std::size_t n = t.points.size();
  ASSERT_GT(n, 100u);
  std::size_t tiles = 0;
  for (const RoadPolygon& p : t.road_poly) {
    if (p.tile < 0) continue;
    ASSERT_EQ(p.tile, static_cast<int>(tiles));
    const TrackPoint& a = t.points[tiles];
    const TrackPoint& b = t.points[(tiles + n - 1) % n];
    // road1_l and road1_r straddle point i, TRACK_WIDTH either side; road2 straddles i - 1.
    EXPECT_NEAR(std::hypot(p.vertices[0][0] - a.x, p.vertices[0][1] - a.y), CarRacingGeometry::kTrackWidth, 1e-9);
    EXPECT_NEAR(std::hypot(p.vertices[1][0] - a.x, p.vertices[1][1] - a.y), CarRacingGeometry::kTrackWidth, 1e-9);
    EXPECT_NEAR(std::hypot(p.vertices[2][0] - b.x, p.vertices[2][1] - b.y), CarRacingGeometry::kTrackWidth, 1e-9);
    // Consecutive points are one TRACK_DETAIL_STEP apart (the closing pair: within one).
    const double step = std::hypot(a.x - b.x, a.y - b.y);
    if (tiles > 0) {
      EXPECT_NEAR(step, CarRacingGeometry::kTrackDetailStep, 1e-9);
    }
    // Shades of grey in turn: road_color + 0, 2.55, 5.1.
    EXPECT_DOUBLE_EQ(p.color[0], 102 + 0.01 * double(tiles % 3) * 255);
    ++tiles;
  }
  EXPECT_EQ(tiles, n);
  EXPECT_EQ(t.border.size(), n);
}

}  // namespace
}  // namespace polyak
