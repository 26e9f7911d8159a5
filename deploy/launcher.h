// `polyak train`: starts the replay shards, the actors and the learner of one run as
// separate OS processes on this host, supervises them and stops them cleanly. Composed of
// RunLayout (deploy/run_layout.h: directory, endpoints, CPUs, command lines), Supervisor
// (deploy/supervisor.h: children, restarts, shutdown order) and ProgressFeed
// (deploy/progress_feed.h: what is printed while it runs).
//
// Layout of a run directory runs/<name>/: config.toml (resolved), command.txt,
// logs/<role>.log (each process's stdout and stderr), eval.csv, metrics.csv,
// episodes.csv, checkpoint/, lock (deploy/run_lock.h: the flock that makes this launcher and
// its children the directory's only owners; a second `polyak train` on it exits 2 naming the
// holder's pid). Every setting is checked (network.host resolved, the replay tables against
// this machine's memory, a resume's --set against the run's) before anything is written, and
// a refused new run leaves no directory behind. Ctrl-C (SIGINT) or SIGTERM is forwarded: the learner
// checkpoints, then everything stops. An actor, a durable shard or the learner that dies
// is restarted (within the config's limits); any other failure stops the others and
// train() returns non-zero after naming the component and its log. With `resume_dir`, a
// stopped run continues: the shards recover their journals, the learner its checkpoint,
// the actors their streams, and the CSV files are appended to.
#pragma once

#include <string>
#include <vector>

#include "deploy/progress.h"

#include "common/config.h"

namespace polyak::deploy {

struct TrainOptions {
  std::string config_path;
  std::vector<std::string> overrides;  // section.key=value, applied after the file
  std::string command_line;            // recorded in the run directory
  std::string code_version;            // recorded in the run directory (version.txt)
  ProgressMode progress = ProgressMode::kAuto;
  bool quiet = false;                  // no progress lines (final line still printed)
  std::string resume_dir;              // continue this run directory (its config.toml)
  bool accept_loss = false;            // with resume_dir: shards start past a corrupt journal, losing its tail
  std::string cpus;                    // "2,3", "0-3": run inside these CPUs ("" = all allowed)
};

// Exit status of the run: 0 when training finished, 1 when a component failed,
// 2 for configuration errors, 130 when interrupted.
int train(const TrainOptions& options);

// The run's configuration as train() takes it: the file's (or the resumed run's) with the
// overrides, every setting checked against this machine, key files as absolute paths (the
// run's config.toml then works from anywhere), security checked before any process starts.
// Throws ConfigError.
RunConfig load_train_config(const TrainOptions& options);

class RunLayout;
// train()'s second half, also a serving host's of a run spread over hosts (deploy/node.h):
// starts the laid-out run's shards, learner and (with `actors`) actors on this host, each
// sharing the run lock `lock_fd`, supervises them until the learner is done, a child failed
// or SIGINT/SIGTERM, stops them in order and prints the final line; returns train()'s code.
int run_roles(const RunLayout& layout, int lock_fd, bool actors, const TrainOptions& options, double start);

// Directory that holds the role executables (the one `polyak` runs from).
std::string executable_dir();

}  // namespace polyak::deploy
