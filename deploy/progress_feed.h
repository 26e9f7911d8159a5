// What `polyak train` reads while a run goes: the rows its learner appends to metrics.csv,
// episodes.csv and eval.csv, fed to Progress (deploy/progress.h) as they arrive.
#pragma once

#include <fstream>
#include <string>
#include <vector>

#include "deploy/progress.h"

namespace polyak::deploy {

// The lines appended to a file since the last call. A last line without its newline is
// left for the next call (the writer is in the middle of it); a missing file has no lines.
class Tail {
 public:
  explicit Tail(std::string path) : path_(std::move(path)) {}
  std::vector<std::string> new_lines();

 private:
  std::string path_;
  std::streamoff offset_ = 0;
};

class ProgressFeed {
 public:
  // The run's eval.csv, metrics.csv and episodes.csv.
  ProgressFeed(Progress& progress, std::string eval_csv, std::string metrics_csv, std::string episodes_csv);

  // At most every 0.2 s: new metrics rows, the newest episode and new evaluations to
  // Progress, then its tick.
  void update(double now_s);
  // Each new evaluation as a line of its own:
  // "eval  env_steps 2000  updates 1000  return -1200.5 ± 80.2  (10 episodes, 3.1 s)".
  void print_new_evals();

 private:
  Progress& progress_;
  Tail eval_, metrics_, episodes_;
  double last_update_ = -1e300;
};

}  // namespace polyak::deploy
