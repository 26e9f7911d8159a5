// `polyak slurm`: a run on a Slurm cluster, as one heterogeneous job that `polyak slurm`
// writes (RUN/slurm/job.sh, a plain sbatch script a user can read, edit and resubmit) and
// submits with sbatch:
//
//   component 0: one node, one task: the replay shards and the learner (`polyak node --serve`,
//                deploy/node.h), on the CPUs Slurm gives the step (the learner takes the
//                lowest of them, not CPU 0);
//   component 1: N nodes, one task each: the actors (`polyak node`), actor i on task i mod N.
//
// The batch script runs `polyak slurm-job RUN`, which starts both as job steps (srun
// --het-group) and supervises them as `polyak train` supervises processes: a dead actor step
// is started again (actor.restarts times), a dead serving step too (learner.restarts times:
// it resumes from the learner's checkpoint, its shards recover their journals, and the actors
// follow its new RUN/rendezvous). Inside a step the same rules hold per process. The job's
// exit status is the run's: 0 trained, 1 failed, 130 stopped (scancel: the learner writes its
// checkpoint, and `polyak slurm --resume RUN` continues the run).
//
// The run directory (run.runs_dir, on a file system every node shares) has the layout of a
// local run, so polyak plot/eval/export and `train --resume` work on it unchanged; in
// addition keys/ (CURVE key pairs made for the run, secret files mode 0600, and the allow-list
// of its client key), slurm/job.sh, rendezvous and logs/slurm-JOBID.out.
#pragma once

#include <string>
#include <vector>

#include "deploy/launcher.h"

namespace polyak::deploy {

struct SlurmOptions {
  TrainOptions train;                    // config, overrides, command line, code version; or resume_dir
  int actor_nodes = 1;                   // nodes of component 1
  int server_cpus = 0;                   // CPUs of the serving task (0: topology.shards + 1, at least 2)
  int actor_cpus = 0;                    // CPUs of each actor task (0: its share of topology.actors)
  std::vector<std::string> sbatch_args;  // more #SBATCH options, for both components (e.g. --partition=gpu)
  std::string host;                      // the serving node's address (default: the one its name resolves to)
  bool curve = true;                     // CURVE with keys made for the run; false: the run secret only
  bool submit = true;                    // false: write the script, print how to submit it
  bool wait = false;                     // sbatch --wait: return when the job ends, with its exit status
};

// Exit status: 2 for bad options or config (nothing submitted, and a new run's directory
// removed again), 1 when sbatch failed, else 0 (or with `wait` the job's status).
int slurm_submit(const SlurmOptions& options);

// The job's driver, run by RUN/slurm/job.sh inside the allocation.
struct SlurmJobOptions {
  std::string run_dir;
  int actor_nodes = 1, server_cpus = 2, actor_cpus = 1;
  std::string host;
};
int slurm_job(const SlurmJobOptions& options);

// The sbatch script of a run (what slurm_submit writes to RUN/slurm/job.sh). Throws
// ConfigError for an sbatch argument or path a script line cannot carry.
std::string slurm_job_script(const std::string& run_dir, const std::string& polyak, const std::string& job_name,
                             const SlurmJobOptions& job, const std::vector<std::string>& sbatch_args);

}  // namespace polyak::deploy
