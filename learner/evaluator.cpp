#include "learner/evaluator.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>

#include "actor/envs/wrappers.h"
#include "common/clock.h"
#include "common/denormals.h"

namespace polyak::learner {

Evaluator::Evaluator(const std::string& env_id, int episodes, const nn::ModelSpec& spec, uint64_t run_seed,
                     PolicyHead head, int first_episode) {
  for (int e = 0; e < episodes; ++e) {
    envs_.push_back(make_wrapped_env(env_id));
    seeds_.push_back(eval_episode_seed(run_seed, first_episode + e));
  }
  const int od = envs_[0]->observation_space().size();
  policy_ = std::make_unique<NetworkPolicy>(envs_[0]->observation_space(), spec, envs_[0]->action_space(), episodes, head);
  obs_.resize(od, episodes);
  action_.resize(size_t(envs_[0]->action_space().size()));
}

EvalResult Evaluator::run(std::span<const float> params, std::span<const float> state) {
  nn::Model& net = policy_->network();
  if (params.size() != net.params().size() || state.size() != net.state().size()) {
    throw std::invalid_argument("Evaluator: given " + std::to_string(params.size()) + " parameters and " +
                                std::to_string(state.size()) + " state values for " + net.describe() + ", which has " +
                                std::to_string(net.params().size()) + " and " + std::to_string(net.state().size()));
  }
  std::ranges::copy(params, net.params().begin());
  std::ranges::copy(state, net.state().begin());
  const int m = int(envs_.size());
  const int od = int(obs_.rows());
  const size_t ad = action_.size();
  std::vector<double> returns(m, 0.0);
  std::vector<bool> done(m, false);
  for (int e = 0; e < m; ++e) envs_[e]->reset(seeds_[e], {obs_.col(e).data(), size_t(od)});
  int active = m;
  while (active > 0) {
    // Finished episodes keep their last observation; their actions are ignored.
    auto a = policy_->deterministic(obs_);
    for (int e = 0; e < m; ++e) {
      if (done[e]) continue;
      scale_action(policy_->action_space(), {a.col(e).data(), ad}, action_);
      const auto r = envs_[e]->step(action_, {obs_.col(e).data(), size_t(od)});
      returns[e] += r.reward;
      if (r.terminated || r.truncated) {
        done[e] = true;
        --active;
      }
    }
  }
  return summarise_returns(std::move(returns));
}

EvalResult summarise_returns(std::vector<double> returns) {
  EvalResult result;
  const int m = int(returns.size());
  result.episodes = m;
  for (double r : returns) result.mean += r / m;
  for (double r : returns) result.std += (r - result.mean) * (r - result.mean) / m;
  result.std = std::sqrt(result.std);
  result.returns = std::move(returns);
  return result;
}

AsyncEvaluator::AsyncEvaluator(const std::string& env_id, int episodes, const nn::ModelSpec& spec, uint64_t run_seed,
                               PolicyHead head, int confirm_episodes)
    : evaluator_(env_id, episodes, spec, run_seed, head), params_(size_t(evaluator_.num_params())),
      state_(size_t(evaluator_.num_state())) {
  if (confirm_episodes > 0) {
    confirmer_ = std::make_unique<Evaluator>(env_id, confirm_episodes, spec, run_seed, head, episodes);
  }
  thread_ = std::thread([this] { run(); });
}

AsyncEvaluator::~AsyncEvaluator() {
  {
    std::lock_guard lock(mutex_);
    quit_ = true;
  }
  changed_.notify_all();
  thread_.join();
}

std::optional<AsyncEvaluator::Finished> AsyncEvaluator::start(std::span<const float> policy_params, const Point& point,
                                                              double confirm_above, std::span<const float> policy_state) {
  if (policy_params.size() != params_.size() || policy_state.size() != state_.size()) {
    throw std::invalid_argument("AsyncEvaluator: parameter or state count differs");
  }
  std::optional<Finished> previous = wait();
  {
    std::lock_guard lock(mutex_);
    std::ranges::copy(policy_params, params_.begin());
    std::ranges::copy(policy_state, state_.begin());
    point_ = point;
    confirm_above_ = confirm_above;
    pending_ = true;
  }
  changed_.notify_all();
  return previous;
}

std::optional<AsyncEvaluator::Finished> AsyncEvaluator::poll() {
  std::lock_guard lock(mutex_);
  if (error_) std::rethrow_exception(std::exchange(error_, nullptr));
  return std::exchange(finished_, std::nullopt);
}

std::optional<AsyncEvaluator::Finished> AsyncEvaluator::wait() {
  std::unique_lock lock(mutex_);
  changed_.wait(lock, [&] { return !pending_ && !running_; });
  if (error_) std::rethrow_exception(std::exchange(error_, nullptr));
  return std::exchange(finished_, std::nullopt);
}

void AsyncEvaluator::run() {
  flush_denormals_to_zero();  // as on the update thread, where evaluations used to run
  std::unique_lock lock(mutex_);
  for (;;) {
    changed_.wait(lock, [&] { return pending_ || quit_; });
    if (!pending_) return;  // quit, nothing left to evaluate
    pending_ = false;
    running_ = true;
    const Point point = point_;
    const double confirm_above = confirm_above_;
    lock.unlock();
    // params_ is the thread's alone while running_: start() waits before writing it.
    std::optional<EvalResult> result, confirmed;
    std::exception_ptr error;
    try {
      result = evaluator_.run(params_, state_);
      if (confirmer_ && result->mean > confirm_above) {
        std::vector<double> all = result->returns;
        const EvalResult more = confirmer_->run(params_, state_);
        all.insert(all.end(), more.returns.begin(), more.returns.end());
        confirmed = summarise_returns(std::move(all));
      }
    } catch (...) {
      error = std::current_exception();  // rethrown on the learner's thread
    }
    const double finished_s = now_seconds();
    lock.lock();
    running_ = false;
    if (result) finished_ = Finished{point, std::move(*result), std::move(confirmed), finished_s};
    error_ = error;
    changed_.notify_all();
  }
}

}  // namespace polyak::learner
