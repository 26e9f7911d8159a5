// `polyak train`: starts the replay shards, the actors and the learner of one run as
// separate OS processes on this host, supervises them and stops them cleanly.
//
// Layout of a run directory runs/<name>/: config.toml (resolved), command.txt,
// logs/<role>.log (each process's stdout and stderr), eval.csv, metrics.csv,
// episodes.csv, checkpoint/. Ctrl-C (SIGINT) or SIGTERM is forwarded: the learner
// checkpoints, then everything stops. If any component fails, the others are stopped and
// train() returns non-zero after naming the component and its log.
#pragma once

#include <string>
#include <vector>

#include "common/config.h"

namespace polyak::deploy {

struct TrainOptions {
  std::string config_path;
  std::vector<std::string> overrides;  // section.key=value, applied after the file
  std::string command_line;            // recorded in the run directory
  bool quiet = false;                  // no progress lines (final line still printed)
};

// Exit status of the run: 0 when training finished, 1 when a component failed,
// 2 for configuration errors, 130 when interrupted.
int train(const TrainOptions& options);

// Directory that holds the role executables (the one `polyak` runs from).
std::string executable_dir();

}  // namespace polyak::deploy
