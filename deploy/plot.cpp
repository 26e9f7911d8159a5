#include "common/csv.h"
#include "deploy/plot.h"

#include <sys/wait.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <optional>
#include <stdexcept>
#include <system_error>

#include "common/subprocess.h"

namespace polyak::deploy {
namespace {
namespace fs = std::filesystem;


double x_of(const EvalPoint& p, XAxis axis) { return axis == XAxis::kEnvSteps ? p.env_steps : p.wall_s; }

std::vector<EvalPoint> sorted_by_x(std::vector<EvalPoint> points, XAxis axis) {
  std::stable_sort(points.begin(), points.end(),
                   [axis](const EvalPoint& a, const EvalPoint& b) { return x_of(a, axis) < x_of(b, axis); });
  return points;
}

// The return of a curve sorted by x, linearly interpolated at x (inside its range).
double interpolate(const std::vector<EvalPoint>& points, XAxis axis, double x) {
  const auto after = std::lower_bound(points.begin(), points.end(), x,
                                      [axis](const EvalPoint& p, double v) { return x_of(p, axis) < v; });
  if (after == points.begin() || x_of(*after, axis) == x) return after->return_mean;
  const auto before = after - 1;
  const double x0 = x_of(*before, axis), x1 = x_of(*after, axis);
  return before->return_mean + (after->return_mean - before->return_mean) * (x - x0) / (x1 - x0);
}

// A gnuplot single-quoted string: only the quote itself needs escaping (doubled).
std::string quoted(const std::string& text) {
  std::string out = "'";
  for (char c : text) out += c == '\'' ? std::string("''") : std::string(1, c);
  return out + "'";
}

// A fresh private directory, removed with everything in it when this goes out of scope.
class TempDir {
 public:
  TempDir() {
    std::string pattern = (fs::temp_directory_path() / "polyak-plot-XXXXXX").string();
    if (!mkdtemp(pattern.data())) throw std::runtime_error("plot: cannot create a temporary directory: " + std::string(std::strerror(errno)));
    path_ = pattern;
  }
  ~TempDir() {
    std::error_code ec;
    fs::remove_all(path_, ec);
  }
  TempDir(const TempDir&) = delete;
  TempDir& operator=(const TempDir&) = delete;
  const fs::path& path() const { return path_; }

 private:
  fs::path path_;
};

// Runs `gnuplot script` with its output in `log`; returns its exit status (128 + the
// signal if it was killed). Throws when gnuplot cannot be started.
int run_gnuplot(const fs::path& script, const fs::path& log) {
  Subprocess::Options options;
  options.argv = {"gnuplot", script.string()};
  options.find_on_path = true;
  options.log_path = log.string();
  std::optional<Subprocess> gnuplot;
  try {
    gnuplot.emplace(std::move(options));
  } catch (const std::system_error& e) {
    if (e.code().value() == ENOENT) {
      throw std::runtime_error("plot: gnuplot not found on PATH (Debian: apt-get install gnuplot-nox, or run deploy/setup.sh)");
    }
    throw std::runtime_error("plot: cannot start gnuplot: " + std::string(std::strerror(e.code().value())));
  }
  const int status = gnuplot->wait().value_or(0);
  return WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
}

}  // namespace

LearningCurve read_learning_curve(const std::string& run_dir) {
  if (!fs::is_directory(run_dir)) throw std::invalid_argument("no run directory " + run_dir);
  const fs::path path = fs::path(run_dir) / "eval.csv";
  std::ifstream in(path);
  if (!in) throw std::invalid_argument("no " + path.string() + " (has the run evaluated yet? is " + run_dir + " a run directory?)");
  const fs::path dir = fs::absolute(run_dir).lexically_normal();
  LearningCurve curve;
  curve.name = (dir.filename().empty() ? dir.parent_path() : dir).filename().string();

  // An empty file (the header not written yet) is, like a header-only one, a run that has
  // not evaluated yet.
  if (in.peek() == std::ifstream::traits_type::eof()) throw std::invalid_argument(path.string() + " holds no evaluation yet");
  const CsvTable table = CsvTable::parse(in, path.string());
  const size_t env_steps = table.column("env_steps"), wall_s = table.column("wall_s"),
               return_mean = table.column("return_mean"), return_std = table.column("return_std");
  for (size_t r = 0; r < table.rows(); ++r) {
    curve.points.push_back({table.number(r, env_steps), table.number(r, wall_s), table.number(r, return_mean),
                            table.number(r, return_std)});
  }
  if (curve.points.empty()) throw std::invalid_argument(path.string() + " holds no evaluation yet");
  return curve;
}

AcrossRuns across_runs(const std::vector<LearningCurve>& runs, XAxis axis) {
  AcrossRuns out;
  if (runs.size() < 2) return out;
  std::vector<std::vector<EvalPoint>> sorted;
  double lo = -INFINITY, hi = INFINITY;
  for (const auto& run : runs) {
    sorted.push_back(sorted_by_x(run.points, axis));
    lo = std::max(lo, x_of(sorted.back().front(), axis));
    hi = std::min(hi, x_of(sorted.back().back(), axis));
  }
  for (const auto& points : sorted) {
    for (const auto& p : points) {
      if (x_of(p, axis) >= lo && x_of(p, axis) <= hi) out.x.push_back(x_of(p, axis));
    }
  }
  std::sort(out.x.begin(), out.x.end());
  out.x.erase(std::unique(out.x.begin(), out.x.end()), out.x.end());
  for (double x : out.x) {
    double sum = 0, low = INFINITY, high = -INFINITY;
    for (const auto& points : sorted) {
      const double y = interpolate(points, axis, x);
      sum += y;
      low = std::min(low, y);
      high = std::max(high, y);
    }
    out.mean.push_back(sum / double(sorted.size()));
    out.min.push_back(low);
    out.max.push_back(high);
  }
  return out;
}

void plot_learning_curves(const std::vector<LearningCurve>& runs, XAxis axis, const std::string& out_png,
                          bool mean_across_runs) {
  if (runs.empty()) throw std::invalid_argument("plot: no runs");
  const TempDir tmp;
  std::vector<std::string> plots;
  char row[128];
  const auto across = mean_across_runs ? across_runs(runs, axis) : AcrossRuns{};
  if (!across.x.empty()) {
    const fs::path data = tmp.path() / "across.dat";
    std::ofstream out(data);
    for (size_t i = 0; i < across.x.size(); ++i) {
      std::snprintf(row, sizeof row, "%.10g %.10g %.10g %.10g\n", across.x[i], across.mean[i], across.min[i], across.max[i]);
      out << row;
    }
    const std::string n = std::to_string(runs.size());
    plots.push_back(quoted(data.string()) + " using 1:3:4 with filledcurves lc rgb '#808080' title 'min-max of " + n + " runs'");
    plots.push_back(quoted(data.string()) + " using 1:2 with lines lw 3 lc rgb 'black' title 'mean of " + n + " runs'");
  }
  for (size_t r = 0; r < runs.size(); ++r) {
    const fs::path data = tmp.path() / ("run" + std::to_string(r) + ".dat");
    std::ofstream out(data);
    for (const auto& p : sorted_by_x(runs[r].points, axis)) {
      std::snprintf(row, sizeof row, "%.10g %.10g %.10g %.10g\n", x_of(p, axis), p.return_mean,
                    p.return_mean - p.return_std, p.return_mean + p.return_std);
      out << row;
    }
    if (runs.size() == 1) {  // one run: its spread over the evaluation's episodes
      plots.push_back(quoted(data.string()) + " using 1:3:4 with filledcurves lc rgb '#80a0ff' title '± std over episodes'");
    }
    plots.push_back(quoted(data.string()) + " using 1:2 with linespoints pt 7 ps 0.6 lw 1.5 title " + quoted(runs[r].name));
  }

  const fs::path png = tmp.path() / "plot.png";
  const fs::path script = tmp.path() / "plot.gp";
  {
    std::ofstream gp(script);
    // noenhanced: run names with '_' or '^' are titles, not markup.
    gp << "set terminal pngcairo size 1000,600 noenhanced\n"
       << "set output " << quoted(png.string()) << "\n"
       << "set title 'evaluation return (deterministic policy)'\n"
       << "set xlabel " << (axis == XAxis::kEnvSteps ? "'environment steps'" : "'wall time (s)'") << "\n"
       << "set ylabel 'return (mean over evaluation episodes)'\n"
       << "set grid\nset key outside right top\n"
       << "set style fill transparent solid 0.3 noborder\n"
       << "plot ";
    for (size_t i = 0; i < plots.size(); ++i) gp << (i ? ", \\\n     " : "") << plots[i];
    gp << "\n";
    if (!gp) throw std::runtime_error("plot: cannot write " + script.string());
  }
  const fs::path log = tmp.path() / "gnuplot.log";
  const int status = run_gnuplot(script, log);
  std::ifstream log_in(log);
  const std::string message((std::istreambuf_iterator<char>(log_in)), std::istreambuf_iterator<char>());
  if (status != 0 || !fs::exists(png) || fs::file_size(png) == 0) {
    throw std::runtime_error("plot: gnuplot failed (exit " + std::to_string(status) + "): " + message);
  }
  std::error_code ec;
  fs::copy_file(png, out_png, fs::copy_options::overwrite_existing, ec);
  if (ec) throw std::runtime_error("plot: cannot write " + out_png + ": " + ec.message());
}

}  // namespace polyak::deploy
