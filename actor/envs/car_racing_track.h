// CarRacing-v3's random track, as Gymnasium 1.4.0's CarRacing._create_track builds it
// (gymnasium/envs/box2d/car_racing.py), from the same NumPy draws in the same order, with
// Python's double arithmetic in its order (this file is compiled with -ffp-contract=off), so
// a seed gives Gymnasium's track bit for bit (tests/actor/envs/car_racing_track_test.cpp,
// against Gymnasium's own tracks).
//
// The rule: 12 checkpoints at noisy angles around a circle, at random radii in
// [TRACK_RAD / 3, TRACK_RAD] (the first and last at 1.5 TRACK_RAD). A point starts at
// (1.5 TRACK_RAD, 0) heading along +y and steps TRACK_DETAIL_STEP at a time, turning by at
// most TRACK_TURN_RATE a step towards the next checkpoint ahead of its polar angle, for up to
// 2500 steps or until it has gone round more than 4 times. The second full lap between two
// passes through the start angle (-pi/12) is the track; an attempt fails (and the caller
// draws again) when no such lap exists or when its ends do not meet within one step. Road
// tiles join consecutive points, TRACK_WIDTH either side; kerbs (red and white) run along the
// outside of turns sharp for BORDER_MIN_COUNT points in a row.
#pragma once

#include <array>
#include <optional>
#include <vector>

#include "common/numpy_random.h"

namespace polyak {

// car_racing.py module constants.
struct CarRacingGeometry {
  static constexpr double kScale = 6.0;                       // SCALE: track scale
  static constexpr double kTrackRad = 900 / kScale;           // TRACK_RAD
  static constexpr double kPlayfield = 2000 / kScale;         // PLAYFIELD: game over boundary
  static constexpr double kTrackDetailStep = 21 / kScale;     // TRACK_DETAIL_STEP
  static constexpr double kTrackTurnRate = 0.31;              // TRACK_TURN_RATE
  static constexpr double kTrackWidth = 40 / kScale;          // TRACK_WIDTH
  static constexpr double kBorder = 8 / kScale;               // BORDER
  static constexpr int kBorderMinCount = 4;                   // BORDER_MIN_COUNT
  static constexpr double kGrassDim = kPlayfield / 20.0;      // GRASS_DIM
  static constexpr int kCheckpoints = 12;                     // _create_track: CHECKPOINTS
};

using Vec2d = std::array<double, 2>;
using Rgbd = std::array<double, 3>;  // colours as car_racing.py keeps them: float64 arrays

struct TrackPoint {
  double alpha = 0;  // polar angle of the point when it was made (in [0, 2 pi) or shifted)
  double beta = 0;   // heading: the mean of the headings before and after the step
  double x = 0, y = 0;
};

// One polygon of self.road_poly, in drawing order: a road tile (tile >= 0, its index into
// the track) or the kerb of the tile before it (tile = -1, red or white).
struct RoadPolygon {
  std::array<Vec2d, 4> vertices{};  // [road1_l, road1_r, road2_r, road2_l] (or the kerb's)
  Rgbd color{};                     // a tile's colour at creation: road_color + 0.01 * (i % 3) * 255
  int tile = -1;
};

struct Track {
  std::array<std::array<double, 3>, CarRacingGeometry::kCheckpoints> checkpoints{};  // (alpha, x, y)
  double start_alpha = 0;
  std::vector<TrackPoint> points;   // self.track: one per tile
  std::vector<bool> border;         // kerb after propagation, one per point
  std::vector<RoadPolygon> road_poly;
};

// One call of _create_track: draws 24 values from `rng` and returns the track, or nullopt
// where Gymnasium's returns False (the caller retries with the next draws, as reset does).
std::optional<Track> create_track_attempt(np::Generator& rng, const Rgbd& road_color);

// reset's loop: attempts until one succeeds. `attempts`, if given, receives how many it took.
// Gymnasium's loop is unbounded; this one throws std::runtime_error after 10,000 failed
// attempts (a generator that never closes a track is a bug, not a track).
Track create_track(np::Generator& rng, const Rgbd& road_color, int* attempts = nullptr);

}  // namespace polyak
