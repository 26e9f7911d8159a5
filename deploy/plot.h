// `polyak plot`: learning curves of runs from their eval.csv files, drawn by gnuplot
// (pngcairo terminal; Debian gnuplot-nox, see deploy/setup.sh).
//
// Each run is one line of evaluation return (return_mean: the mean over the evaluation's
// episodes) against env_steps or wall_s. With two or more runs, their mean across runs is
// drawn too, with a band from the lowest to the highest run (min-max: with the usual 3-5
// seeds a standard deviation says little, the extremes show the real spread). Across runs
// the curves are compared at common x: every x at which any run was evaluated, inside the
// range that all runs cover (no extrapolation), each run linearly interpolated there.
#pragma once

#include <string>
#include <vector>

namespace polyak::deploy {

struct EvalPoint {
  double env_steps = 0, wall_s = 0, return_mean = 0, return_std = 0;
};

struct LearningCurve {
  std::string name;  // the run directory's name, the line's title
  std::vector<EvalPoint> points;
};

enum class XAxis { kEnvSteps, kWallSeconds };

// Reads RUN_DIR/eval.csv (columns env_steps,updates,wall_s,policy_version,return_mean,
// return_std,episodes). Throws std::invalid_argument when the directory or eval.csv is
// missing or has no evaluation yet (the command line named no plottable run: exit 2) and
// std::runtime_error "FILE:LINE: reason" for a malformed header or row (exit 1).
LearningCurve read_learning_curve(const std::string& run_dir);

// The mean, lowest and highest return across runs at common x (see above); empty when
// fewer than two runs are given or their x ranges do not overlap.
struct AcrossRuns {
  std::vector<double> x, mean, min, max;
};
AcrossRuns across_runs(const std::vector<LearningCurve>& runs, XAxis axis);

// Writes the data files and a gnuplot script into a fresh temporary directory, runs
// `gnuplot` (found on PATH) and removes the directory. Without `mean_across_runs` (runs of
// different configurations, an algorithm comparison) each run is only its own line. Throws
// std::runtime_error when gnuplot is missing or fails (with its message) or out_png is not
// written.
void plot_learning_curves(const std::vector<LearningCurve>& runs, XAxis axis, const std::string& out_png,
                          bool mean_across_runs = true);

}  // namespace polyak::deploy
