// Everything the learner logs, in one place: metrics.csv, eval.csv and episodes.csv in the
// run directory and, with learner.tensorboard, the same values as TensorBoard curves in
// run_dir/tb. Each value is declared once (metrics_log.cpp: its CSV column and its tag),
// so the CSV files and TensorBoard cannot drift apart. Every curve is plotted against the
// run's env steps; the tag names are stable and documented in deploy/docs/metrics.md.
//
// Not thread-safe: the learner's update thread owns it. Rows are flushed as written (a
// reader of the CSV files, `polyak train`'s progress line, sees them at once).
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "common/csv.h"
#include "common/tensorboard.h"

namespace polyak::learner {

// One row of metrics.csv: the rates and means of the interval since the last row.
struct TrainingMetrics {
  double wall_s = 0;
  double env_steps = 0;
  double updates = 0;
  double updates_per_s = 0;
  double env_steps_per_s = 0;
  double critic_loss = 0;  // means over the interval's updates (0 without any)
  double actor_loss = 0;
  double q_mean = 0;
  double replay_size = 0;
  double sample_wait_frac = 0;
  double policy_version = 0;
  double insert_rate = 0;  // TensorBoard only: transitions inserted per second
  double sample_rate = 0;  // TensorBoard only: transitions sampled per second
  double temperature = 0;  // TensorBoard only, SAC: alpha after the last actor update
  double entropy = 0;      // TensorBoard only, SAC: -mean log pi of that update's samples
  double refused_clients = 0;  // TensorBoard only: clients the weights and episode sockets refused so far
  bool has_losses = false; // the interval had updates: the losses are curve points
  bool has_temperature = false;  // the algorithm has a temperature (SAC) and updated it
};

// One row of eval.csv.
struct EvaluationMetrics {
  double env_steps = 0;
  double updates = 0;
  double wall_s = 0;
  double policy_version = 0;
  double return_mean = 0;
  double return_std = 0;
  double episodes = 0;
};

// One finished training episode, as an actor reported it.
struct EpisodeMetrics {
  uint32_t actor = 0;
  double actor_env_steps = 0;  // that actor's own steps (episodes.csv)
  double episode_return = 0;
  double length = 0;
  double policy_version = 0;   // of the policy that played it
  double wall_s = 0;
  double run_env_steps = 0;    // the run's env steps when it arrived (the curves' x)
  double policy_lag = 0;       // versions published since
  double blocked_s = 0;        // the actor's time waiting for replay so far
};

class MetricsLog {
 public:
  // Opens the three CSV files in `run_dir` (appending when `resume`) and, with
  // `tensorboard`, a new events file in run_dir/tb. `actors` names the per-actor curves.
  // Throws std::runtime_error naming a file that cannot be created.
  MetricsLog(const std::string& run_dir, bool resume, bool tensorboard, int actors, double start_unix_s);
  MetricsLog(const MetricsLog&) = delete;
  MetricsLog& operator=(const MetricsLog&) = delete;

  void training(const TrainingMetrics& m);
  void evaluation(const EvaluationMetrics& m);
  void episode(const EpisodeMetrics& m);

 private:
  void curve(const std::string& tag, double env_steps, double value, double wall_s);

  CsvWriter metrics_csv_, eval_csv_, episodes_csv_;
  std::optional<TensorBoardWriter> tb_;
  std::vector<std::string> blocked_tags_;  // "actor/<id>/blocked_s"
  double start_unix_s_;
};

// The column names of metrics.csv, eval.csv and episodes.csv, in order (what `polyak train`
// and `polyak plot` read, and deploy/docs/metrics.md documents).
std::vector<std::string> training_columns();
std::vector<std::string> evaluation_columns();
std::vector<std::string> episode_columns();
// Every TensorBoard tag the learner writes; the per-actor one as "actor/<i>/blocked_s".
std::vector<std::string> logged_tags();

// On resume: keeps the header and the rows of run_dir's metrics.csv and eval.csv whose
// `updates` is at most `updates` (the rows a learner wrote after its last checkpoint belong
// to a timeline that was lost). Each file is replaced atomically. Throws FileError.
void truncate_after_updates(const std::string& run_dir, uint64_t updates);

}  // namespace polyak::learner
