// What `polyak train` shows while a run goes: on a terminal one status line redrawn in
// place, elsewhere (a log file, CI) a plain line every few seconds; evaluations always as
// lines of their own. `--progress auto|always|never` (auto: a status line when stdout is a
// terminal).
#pragma once

#include <cstdint>
#include <deque>
#include <optional>
#include <ostream>
#include <string>
#include <utility>

namespace polyak::deploy {

enum class ProgressMode { kAuto, kAlways, kNever };
// "auto", "always" or "never"; std::invalid_argument naming the choices otherwise.
ProgressMode parse_progress_mode(const std::string& text);

// The latest figures of a run, from its metrics.csv, episodes.csv and eval.csv rows.
struct ProgressState {
  int64_t total_env_steps = 0;
  int64_t replay_capacity = 0;
  double wall_s = 0;
  int64_t env_steps = 0;
  int64_t updates = 0;
  double updates_per_s = 0;
  double env_steps_per_s = 0;
  int64_t replay_size = 0;
  int64_t learner_version = 0;                // the policy version the learner publishes
  std::optional<int64_t> actor_version;       // the version behind the newest reported episode
  std::optional<double> eval_return;          // the newest evaluation's mean return
  std::optional<double> eta_s;                // seconds to total_env_steps at the recent rate
};

// "env steps 12000/20000 60%  1850 steps/s  296 updates/s  replay 12000/200000  lag 2
// eval -180.3  ETA 4s": unknown figures are left out.
std::string status_line(const ProgressState& state);

class Progress {
 public:
  // `terminal`: whether `out` is a terminal (decides kAuto).
  Progress(ProgressMode mode, bool terminal, std::ostream& out, int64_t total_env_steps,
           int64_t replay_capacity);

  // A metrics.csv row: wall_s, env_steps, updates, updates_per_s, env_steps_per_s, ...,
  // replay_size (column 8), ..., policy_version (column 10).
  void metrics_row(const std::string& csv_line);
  void episode_row(const std::string& csv_line);  // episodes.csv: policy_version is column 4
  void eval_row(const std::string& csv_line);     // eval.csv: return_mean is column 4

  // Prints a line of its own (an evaluation, a restart): the status line is cleared first
  // and redrawn after.
  void line(const std::string& text);
  // Redraws the status line (terminal) or prints it every `log_every_s` (otherwise).
  void tick(double now_s, double log_every_s = 5.0);
  // Leaves the terminal on a fresh line.
  void finish();

  const ProgressState& state() const { return state_; }

 private:
  bool status_on_terminal() const;

  ProgressMode mode_;
  bool terminal_;
  std::ostream& out_;
  ProgressState state_;
  std::deque<std::pair<double, int64_t>> recent_;  // (wall_s, env_steps) of the last 30 s
  bool drawn_ = false;
  double last_draw_ = -1e300;
};

}  // namespace polyak::deploy
