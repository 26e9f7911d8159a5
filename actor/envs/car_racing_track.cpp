#include "actor/envs/car_racing_track.h"

#include <algorithm>
#include <cmath>
#include <numbers>
#include <stdexcept>
#include <utility>

namespace polyak {
namespace {

using G = CarRacingGeometry;
constexpr double kPi = std::numbers::pi;  // math.pi

// Python's index into a list of n: i may be negative (down to -n), counting from the end.
std::size_t wrap(long i, std::size_t n) { return static_cast<std::size_t>(i < 0 ? i + static_cast<long>(n) : i); }

double np_sign(double x) { return x > 0 ? 1.0 : (x < 0 ? -1.0 : 0.0); }

constexpr int kN = G::kCheckpoints;

// Create checkpoints: (noise, rad) drawn for every checkpoint, the first and last then
// overridden (their draws are still made).
void draw_checkpoints(np::Generator& rng, Track& out) {
  for (int c = 0; c < kN; ++c) {
    const double noise = rng.uniform(0, 2 * kPi * 1 / kN);
    double alpha = 2 * kPi * c / kN + noise;
    double rad = rng.uniform(G::kTrackRad / 3, G::kTrackRad);
    if (c == 0) {
      alpha = 0;
      rad = 1.5 * G::kTrackRad;
    }
    if (c == kN - 1) {
      alpha = 2 * kPi * c / kN;
      out.start_alpha = 2 * kPi * (-0.5) / kN;
      rad = 1.5 * G::kTrackRad;
    }
    out.checkpoints[static_cast<std::size_t>(c)] = {alpha, rad * std::cos(alpha), rad * std::sin(alpha)};
  }
}

// Go from one checkpoint to another to create the track: up to 2500 steps, or until the
// path has gone round more than 4 times.
std::vector<TrackPoint> trace_path(const Track& out) {
  double x = 1.5 * G::kTrackRad, y = 0, beta = 0;
  long dest_i = 0;
  int laps = 0;
  int no_freeze = 2500;
  bool visited_other_side = false;
  std::vector<TrackPoint> track;
  track.reserve(2500);
  while (true) {
    double alpha = std::atan2(y, x);
    if (visited_other_side && alpha > 0) {
      laps += 1;
      visited_other_side = false;
    }
    if (alpha < 0) {
      visited_other_side = true;
      alpha += 2 * kPi;
    }

    // Find the destination: the first checkpoint (from dest_i on) not behind alpha; after a
    // full round without one, look again a turn earlier.
    double dest_x = 0, dest_y = 0;
    while (true) {
      bool failed = true;
      while (true) {
        const auto& cp = out.checkpoints[static_cast<std::size_t>(dest_i % kN)];
        dest_x = cp[1];
        dest_y = cp[2];
        if (alpha <= cp[0]) {
          failed = false;
          break;
        }
        dest_i += 1;
        if (dest_i % kN == 0) break;
      }
      if (!failed) break;
      alpha -= 2 * kPi;
    }

    const double r1x = std::cos(beta);
    const double r1y = std::sin(beta);
    const double p1x = -r1y;
    const double p1y = r1x;
    const double dest_dx = dest_x - x;  // vector towards destination
    const double dest_dy = dest_y - y;
    // destination vector projected on rad:
    double proj = r1x * dest_dx + r1y * dest_dy;
    while (beta - alpha > 1.5 * kPi) beta -= 2 * kPi;
    while (beta - alpha < -1.5 * kPi) beta += 2 * kPi;
    const double prev_beta = beta;
    proj *= G::kScale;
    if (proj > 0.3) beta -= std::min(G::kTrackTurnRate, std::abs(0.001 * proj));
    if (proj < -0.3) beta += std::min(G::kTrackTurnRate, std::abs(0.001 * proj));
    x += p1x * G::kTrackDetailStep;
    y += p1y * G::kTrackDetailStep;
    track.push_back({alpha, prev_beta * 0.5 + beta * 0.5, x, y});
    if (laps > 4) break;
    no_freeze -= 1;
    if (no_freeze == 0) break;
  }
  return track;
}

// Find the closed loop range i1..i2: scanning back from the end, the last two passes through
// the start angle (the first loop is ignored, the second is kept). Empty: none.
std::optional<std::pair<long, long>> find_lap(const std::vector<TrackPoint>& track, double start_alpha) {
  long i1 = -1, i2 = -1;
  long i = static_cast<long>(track.size());
  while (true) {
    i -= 1;
    if (i == 0) return std::nullopt;  // Failed
    const bool pass_through_start = track[static_cast<std::size_t>(i)].alpha > start_alpha &&
                                    track[static_cast<std::size_t>(i - 1)].alpha <= start_alpha;
    if (pass_through_start && i2 == -1) {
      i2 = i;
    } else if (pass_through_start && i1 == -1) {
      i1 = i;
      break;
    }
  }
  return std::make_pair(i1, i2);
}

// Red-white border on hard turns: BORDER_MIN_COUNT turns in a row, each sharper than a fifth
// of the turn rate, all to the same side; then spread back over the points before.
std::vector<bool> find_kerbs(const std::vector<TrackPoint>& t) {
  const std::size_t n = t.size();
  std::vector<bool> border(n, false);
  for (std::size_t k = 0; k < n; ++k) {
    bool good = true;
    double oneside = 0;
    for (int neg = 0; neg < G::kBorderMinCount; ++neg) {
      const double beta1 = t[wrap(static_cast<long>(k) - neg - 0, n)].beta;
      const double beta2 = t[wrap(static_cast<long>(k) - neg - 1, n)].beta;
      good = good && (std::abs(beta1 - beta2) > G::kTrackTurnRate * 0.2);
      oneside += np_sign(beta1 - beta2);
    }
    good = good && (std::abs(oneside) == G::kBorderMinCount);
    border[k] = good;
  }
  // In place, as Gymnasium does: a flag spread to the last points (through negative indices)
  // spreads again when the loop reaches them.
  for (std::size_t k = 0; k < n; ++k) {
    for (int neg = 0; neg < G::kBorderMinCount; ++neg) {
      const std::size_t j = wrap(static_cast<long>(k) - neg, n);
      border[j] = border[j] || border[k];
    }
  }
  return border;
}

// Create tiles (and kerbs), in drawing order.
std::vector<RoadPolygon> road_polygons(const std::vector<TrackPoint>& t, const std::vector<bool>& border,
                                       const Rgbd& road_color) {
  const std::size_t n = t.size();
  std::vector<RoadPolygon> road_poly;
  road_poly.reserve(2 * n);
  for (std::size_t k = 0; k < n; ++k) {
    const TrackPoint& p1 = t[k];
    const TrackPoint& p2 = t[wrap(static_cast<long>(k) - 1, n)];
    const Vec2d road1_l = {p1.x - G::kTrackWidth * std::cos(p1.beta), p1.y - G::kTrackWidth * std::sin(p1.beta)};
    const Vec2d road1_r = {p1.x + G::kTrackWidth * std::cos(p1.beta), p1.y + G::kTrackWidth * std::sin(p1.beta)};
    const Vec2d road2_l = {p2.x - G::kTrackWidth * std::cos(p2.beta), p2.y - G::kTrackWidth * std::sin(p2.beta)};
    const Vec2d road2_r = {p2.x + G::kTrackWidth * std::cos(p2.beta), p2.y + G::kTrackWidth * std::sin(p2.beta)};
    RoadPolygon tile;
    tile.vertices = {road1_l, road1_r, road2_r, road2_l};
    const double c = 0.01 * static_cast<double>(k % 3) * 255;
    tile.color = {road_color[0] + c, road_color[1] + c, road_color[2] + c};
    tile.tile = static_cast<int>(k);
    road_poly.push_back(tile);
    if (border[k]) {
      const double side = np_sign(p2.beta - p1.beta);
      const Vec2d b1_l = {p1.x + side * G::kTrackWidth * std::cos(p1.beta), p1.y + side * G::kTrackWidth * std::sin(p1.beta)};
      const Vec2d b1_r = {p1.x + side * (G::kTrackWidth + G::kBorder) * std::cos(p1.beta),
                          p1.y + side * (G::kTrackWidth + G::kBorder) * std::sin(p1.beta)};
      const Vec2d b2_l = {p2.x + side * G::kTrackWidth * std::cos(p2.beta), p2.y + side * G::kTrackWidth * std::sin(p2.beta)};
      const Vec2d b2_r = {p2.x + side * (G::kTrackWidth + G::kBorder) * std::cos(p2.beta),
                          p2.y + side * (G::kTrackWidth + G::kBorder) * std::sin(p2.beta)};
      RoadPolygon kerb;
      kerb.vertices = {b1_l, b1_r, b2_r, b2_l};
      kerb.color = k % 2 == 0 ? Rgbd{255, 255, 255} : Rgbd{255, 0, 0};
      kerb.tile = -1;
      road_poly.push_back(kerb);
    }
  }
  return road_poly;
}

}  // namespace

std::optional<Track> create_track_attempt(np::Generator& rng, const Rgbd& road_color) {
  Track out;
  draw_checkpoints(rng, out);
  const std::vector<TrackPoint> track = trace_path(out);
  const std::optional<std::pair<long, long>> lap = find_lap(track, out.start_alpha);
  if (!lap) return std::nullopt;  // Failed
  const auto [i1, i2] = *lap;
  // track = track[i1 : i2 - 1]. (A slice this short would make Gymnasium fail below, on an
  // empty list or on kerb indices past its start; a lap has hundreds of points with these
  // constants, so it cannot happen: refused all the same.)
  if (i2 - 1 - i1 <= G::kBorderMinCount) return std::nullopt;
  out.points.assign(track.begin() + i1, track.begin() + (i2 - 1));
  const std::vector<TrackPoint>& t = out.points;
  const std::size_t n = t.size();

  // Length of the perpendicular jump that puts together head and tail.
  const double first_beta = t[0].beta;
  const double first_perp_x = std::cos(first_beta);
  const double first_perp_y = std::sin(first_beta);
  const double gx = first_perp_x * (t[0].x - t[n - 1].x);
  const double gy = first_perp_y * (t[0].y - t[n - 1].y);
  const double well_glued_together = std::sqrt(gx * gx + gy * gy);
  if (well_glued_together > G::kTrackDetailStep) return std::nullopt;

  out.border = find_kerbs(t);
  out.road_poly = road_polygons(t, out.border, road_color);
  return out;
}

Track create_track(np::Generator& rng, const Rgbd& road_color, int* attempts) {
  constexpr int kMaxAttempts = 10000;
  for (int a = 1; a <= kMaxAttempts; ++a) {
    if (std::optional<Track> track = create_track_attempt(rng, road_color)) {
      if (attempts != nullptr) *attempts = a;
      return std::move(*track);
    }
  }
  throw std::runtime_error("CarRacing-v3: no closed track in 10000 attempts");
}

}  // namespace polyak
