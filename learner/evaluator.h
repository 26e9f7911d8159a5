// Evaluation of the deterministic policy (noise off) over M episodes, run by the learner
// on environments of its own. All M episodes advance together, one batched forward pass
// per step. Episode e always starts from seed eval_episode_seed(run_seed, e), so
// successive evaluations are compared on the same starting states (and `polyak eval` of a
// finished run, with the run's seed, starts from them too).
#pragma once

#include <condition_variable>
#include <exception>
#include <limits>
#include <memory>
#include <mutex>
#include <optional>
#include <span>
#include <thread>
#include <string>
#include <vector>

#include "actor/envs/env.h"
#include "common/network_policy.h"
#include "common/rng.h"

namespace polyak::learner {

struct EvalResult {
  double mean = 0;
  double std = 0;  // population standard deviation over episodes
  int episodes = 0;
  std::vector<double> returns;
};

// The mean and population standard deviation (divided by the count, not count - 1) of
// episode returns; eval.csv's return_std and `polyak eval` report this one.
EvalResult summarise_returns(std::vector<double> returns);

class Evaluator {
 public:
  // `head`: how the policy network's output reads (common/policy_head.h): its
  // deterministic action is evaluated (SAC: tanh of the mean).
  // Episode e of the `episodes` starts from eval_episode_seed(run_seed, first_episode + e).
  // `spec`: what the policy network is made of (common/nn/model.h).
  Evaluator(const std::string& env_id, int episodes, const nn::ModelSpec& spec, uint64_t run_seed,
            PolicyHead head = PolicyHead::kTanh, int first_episode = 0);

  // Evaluates the policy whose parameters are `params` and whose state (BatchNorm's running
  // statistics; empty for a network without) is `state`, each flat in the layout of the
  // evaluator's network (std::invalid_argument for other sizes).
  EvalResult run(std::span<const float> params, std::span<const float> state = {});
  int num_params() const { return policy_->network().num_params(); }
  int num_state() const { return int(policy_->network().state().size()); }

 private:
  std::vector<std::unique_ptr<Env>> envs_;
  std::unique_ptr<NetworkPolicy> policy_;
  std::vector<uint64_t> seeds_;
  Eigen::MatrixXf obs_;  // obs_dim x M
  std::vector<float> action_;
};

// Runs an Evaluator on a thread of its own, so that evaluating never stalls the updates: the
// learner hands it a copy of the policy's parameters and goes on; the result is collected
// later with poll(). One evaluation at a time: start() waits for the previous one when it
// has not finished yet (the next evaluation point came sooner than the last one took).
// The thread runs with subnormals flushed to zero like the update thread (so results are
// those of an evaluation on the update thread), on the CPUs of the thread that made it.
class AsyncEvaluator {
 public:
  // What an evaluation is of: the run's position when the parameters were taken.
  struct Point {
    uint64_t env_steps = 0;
    uint64_t updates = 0;
    uint64_t policy_version = 0;
  };
  struct Finished {
    Point point;
    EvalResult result;
    // When the evaluation was confirmed (see start()): its episodes and the confirm_episodes
    // more, together.
    std::optional<EvalResult> confirmed;
    double finished_s = 0;  // common/clock.h now_seconds() when it finished
  };

  // `confirm_episodes` > 0: an evaluation whose mean beats start()'s confirm_above is run
  // again on that many episodes more, from the starts that follow the evaluation's own
  // (episodes `episodes` .. episodes + confirm_episodes - 1 of the run's seed), before it
  // is reported: a best checkpoint chosen on a few episodes is often a lucky draw.
  AsyncEvaluator(const std::string& env_id, int episodes, const nn::ModelSpec& spec, uint64_t run_seed,
                 PolicyHead head = PolicyHead::kTanh, int confirm_episodes = 0);
  ~AsyncEvaluator();  // finishes the running evaluation, then joins
  AsyncEvaluator(const AsyncEvaluator&) = delete;
  AsyncEvaluator& operator=(const AsyncEvaluator&) = delete;

  // Copies `policy_params` and `policy_state` (Evaluator::run's; no allocation) and starts
  // evaluating them. Returns the previous evaluation if start() had to wait for it. With
  // confirm episodes, one whose mean is above `confirm_above` is also confirmed.
  std::optional<Finished> start(std::span<const float> policy_params, const Point& point,
                                double confirm_above = std::numeric_limits<double>::infinity(),
                                std::span<const float> policy_state = {});
  // The finished evaluation, once, if there is one; never blocks.
  std::optional<Finished> poll();
  // Waits for the running evaluation, if any, and returns it.
  std::optional<Finished> wait();

 private:
  void run();

  Evaluator evaluator_;
  std::unique_ptr<Evaluator> confirmer_;  // null without confirm episodes
  double confirm_above_ = 0;   // guarded by mutex_, with point_
  std::vector<float> params_, state_;  // guarded by mutex_ while an evaluation is pending
  std::mutex mutex_;
  std::condition_variable changed_;
  bool pending_ = false;       // params_ and point_ wait for the thread
  bool running_ = false;
  bool quit_ = false;
  Point point_;
  std::optional<Finished> finished_;
  std::exception_ptr error_;   // an evaluation that threw, for poll() or wait() to rethrow
  std::thread thread_;
};

// The reset seed of evaluation episode `episode` of a run seeded `run_seed`.
inline uint64_t eval_episode_seed(uint64_t run_seed, int episode) {
  return derive_seed(run_seed, SeedStream::kEvaluation, uint64_t(episode));
}

// The reset seed of episode `episode` of `polyak eval` without --seed: a stream of its own,
// so none of its starts is one the run's evaluations (and its best checkpoint) were chosen on.
inline uint64_t fresh_eval_episode_seed(uint64_t run_seed, int episode) {
  return derive_seed(run_seed, SeedStream::kFreshEvaluation, uint64_t(episode));
}

}  // namespace polyak::learner
