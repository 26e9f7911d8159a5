// The learner process: sample -> update -> publish -> evaluate -> checkpoint, as small
// roles composed by one class.
//
//   Algorithm        (learner/algorithm.h)        the update rule: TD3, DDPG, ...
//   BatchPipeline    (learner/batch_pipeline.h)   batches from every shard, on a thread of its own
//   PolicyPublisher  (common/policy_weights.h)    weights to the actors (XPUB)
//   EpisodeReports   (learner/episode_reports.h)  finished episodes from the actors (PULL)
//   AsyncEvaluator   (learner/evaluator.h)        evaluations on a thread of their own
//   MetricsLog       (learner/metrics_log.h)      metrics.csv, eval.csv, episodes.csv, tb/
//   checkpoints      (learner/checkpoint.h)       the algorithm's whole state, atomically, and
//                                                 the best evaluation's as RUN/best
//
// Training ends when the shards hold run.total_env_steps transitions; then it runs a final
// evaluation, writes the checkpoint and broadcasts Shutdown.
#pragma once

#include <atomic>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "actor/envs/spec.h"
#include "common/config.h"
#include "common/policy_weights.h"
#include "learner/algorithm.h"
#include "learner/random_shift.h"
#include "learner/batch_pipeline.h"
#include "learner/checkpoint.h"
#include "learner/episode_reports.h"
#include "learner/evaluator.h"
#include "learner/metrics_log.h"

namespace polyak::learner {

struct LearnerEndpoints {
  std::vector<std::string> replay;  // one per shard (connect)
  std::string weights;              // bind (PUB)
  std::string episodes;             // bind (PULL)
};

struct LearnerResult {
  double return_mean = 0;
  double return_std = 0;
  int episodes = 0;
  uint64_t env_steps = 0;
  uint64_t updates = 0;
  double wall_s = 0;
  uint64_t rejected_reports = 0;  // episode reports refused (malformed or implausible)
};

class Learner {
 public:
  // Builds every role, resuming from the newest checkpoint in `run_dir` if there is one (a
  // learner restarted after a crash, or `polyak train --resume`). `start_unix_s` is when
  // the run started (wall_s = 0). With `cpu` >= 0 the calling thread (the update loop) is
  // pinned to that CPU once the sockets and the helper threads exist, so ZeroMQ's I/O
  // thread, the replay I/O thread and the evaluator stay free to run on the other CPUs.
  // Throws std::runtime_error naming what does not fit (a checkpoint of another run,
  // endpoints that do not match the topology, a socket that cannot bind).
  Learner(const RunConfig& config, const LearnerEndpoints& endpoints, const std::string& run_dir,
          double start_unix_s, int cpu);
  Learner(const Learner&) = delete;
  Learner& operator=(const Learner&) = delete;

  // One turn: episode reports, at most one update (waiting up to 50 ms for a batch),
  // publishing, evaluation and checkpoint cadence, a metrics row once an interval has
  // passed. Returns false once the shards hold run.total_env_steps transitions.
  bool step();
  // The final evaluation (waited for), the last checkpoint, Shutdown to the actors.
  // `interrupted`: the run was stopped by a signal (said in the Shutdown). A resumed
  // learner stopped before its replay was confirmed (replay_confirmed) writes neither.
  LearnerResult finish(bool interrupted);
  // Whether the shards have reported at least the env steps of the checkpoint resumed from
  // (always for a fresh run, or without durable replay). Until then nothing is appended
  // to metrics.csv or eval.csv and no checkpoint is written: a resume whose shards fail to
  // recover (a corrupt snapshot) must not leave rows going backwards behind.
  bool replay_confirmed();

 private:
  struct Interval {  // what metrics.csv's next row summarises
    double since_s = 0;
    uint64_t updates = 0, env_steps = 0;
    double waited_s = 0;
    double loss_sum = 0, q_sum = 0, actor_loss = 0;
    bool has_temperature = false;  // SAC: the last actor update's alpha and entropy
    double temperature = 0, entropy = 0;
    uint64_t losses = 0;
  };

  double wall() const;
  void take_reports();
  void update(BatchSlot& slot);
  void evaluate(uint64_t env_steps);
  void record(const AsyncEvaluator::Finished& finished);
  void log_metrics(uint64_t env_steps);
  void checkpoint();

  RunConfig config_;
  std::string run_dir_;
  const EnvSpec env_;  // run.env inside the run's wrappers
  std::unique_ptr<Algorithm> algorithm_;
  std::optional<BatchShift> shift_;  // learner.random_shift > 0: DrQ's augmentation of every batch
  const bool prioritized_;  // replay.selector: TD errors go back as priorities
  CheckpointInfo resumed_;
  double start_unix_s_, start_mono_;
  std::unique_ptr<AsyncEvaluator> evaluator_;
  zmq::context_t context_{1};
  std::unique_ptr<bus::Security> security_;
  std::unique_ptr<PolicyPublisher> publisher_;
  std::unique_ptr<EpisodeReports> reports_;
  std::unique_ptr<BatchPipeline> pipeline_;
  std::unique_ptr<MetricsLog> metrics_;
  uint64_t version_ = 0;
  uint64_t next_eval_ = 0;
  std::optional<double> best_return_;  // of RUN/best (learner/checkpoint.h), if there is one
  bool replay_confirmed_ = false;  // latched by replay_confirmed()
  Interval interval_;
  LearnerResult result_;
};

// Runs a whole training session with a Learner until training is done or `stop` is set,
// then finishes it. Writes eval.csv, metrics.csv, episodes.csv, checkpoints/ and (with
// learner.tensorboard) tb/ into `run_dir`.
LearnerResult run_learner(const RunConfig& config, const LearnerEndpoints& endpoints, const std::string& run_dir,
                          double start_unix_s, int cpu, const std::atomic<bool>& stop);

// Seconds since the Unix epoch (wall clock).
double unix_seconds();

}  // namespace polyak::learner
