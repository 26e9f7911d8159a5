#include "deploy/bench.h"

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <exception>
#include <sstream>
#include <stdexcept>
#include <thread>
#include <vector>

#include "actor/envs/wrappers.h"
#include "common/network_policy.h"
#include "common/affinity.h"
#include "common/denormals.h"
#include "common/rng.h"
#include "learner/learner.h"
#include "learner/td3.h"
#include "replay/sampler.h"

namespace polyak::deploy {
namespace {

using Clock = std::chrono::steady_clock;

double seconds_since(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }

// Calls `step` until `seconds` passed (checking the clock every `stride` calls); returns
// calls per second.
template <class Step>
double rate(double seconds, int stride, Step&& step) {
  int64_t calls = 0;
  const auto t0 = Clock::now();
  double elapsed = 0;
  do {
    for (int i = 0; i < stride; ++i) step();
    calls += stride;
    elapsed = seconds_since(t0);
  } while (elapsed < seconds);
  return double(calls) / elapsed;
}

double bench_updates(const RunConfig& config, int obs_dim, int action_dim, double seconds) {
  const auto algorithm = learner::make_algorithm(config, run_env_spec(config));
  const int batch = config.learner.batch_size;
  replay::Batch b(obs_dim, action_dim, batch);
  Rng rng(1);
  for (auto* m : {&b.obs, &b.next_obs, &b.actions}) {
    for (Eigen::Index i = 0; i < m->size(); ++i) m->data()[i] = float(rng.uniform(-1, 1));
  }
  for (Eigen::Index i = 0; i < batch; ++i) b.rewards[i] = float(rng.uniform(-1, 1));
  b.discounts.setConstant(float(config.learner.gamma));
  rate(std::min(0.2, seconds / 4), 1, [&] { algorithm->update(b); });  // warm caches and Adam
  return rate(seconds, 1, [&] { algorithm->update(b); });
}

double bench_env(const RunConfig& config, double seconds) {
  auto env = make_run_env(config);
  const int od = env->observation_space().size();
  const int ad = env->action_space().size();
  NetworkPolicy policy(env->observation_space(), policy_model_spec(config), env->action_space(), 1, policy_head(config));
  Rng rng(2);
  policy.network().init(rng, std::nullopt);
  std::vector<float> obs(static_cast<size_t>(od)), action(static_cast<size_t>(ad));
  uint64_t episode = 0;
  env->reset(episode, obs);
  return rate(seconds, 64, [&] {
    policy.act(obs, action);
    const StepResult r = env->step(action, obs);
    if (r.terminated || r.truncated) env->reset(++episode, obs);
  });
}

}  // namespace

BenchResult bench_config(const RunConfig& config, double seconds, int cpu) {
  if (!(seconds > 0)) throw std::invalid_argument("bench: --seconds must be > 0");
  const EnvSpec spec = run_env_spec(config);
  const int od = spec.observation.size();
  const int ad = spec.action.size();
  // Networks that do not fit are refused as `polyak train` refuses them, naming the layer.
  try {
    learner::check_networks(config, spec);
  } catch (const std::invalid_argument& e) {
    throw ConfigError(std::string("learner layers: ") + e.what());
  }
  BenchResult r;
  // The update as the learner runs it: subnormals flushed, pinned; on a thread of its own
  // so that the pinning and the flush do not outlive the measurement. What it throws is
  // thrown here.
  std::exception_ptr failed;
  std::thread learner([&] {
    try {
      if (cpu >= 0) pin_to_cpus({cpu});
      flush_denormals_to_zero();
      r.updates_per_s = bench_updates(config, od, ad, seconds);
    } catch (...) {
      failed = std::current_exception();
    }
  });
  learner.join();
  if (failed) std::rethrow_exception(failed);
  r.env_steps_per_s = bench_env(config, seconds);
  const int64_t after_warmup = std::max<int64_t>(0, config.run.total_env_steps - config.replay.min_size);
  r.run_updates = int64_t(double(after_warmup) * config.replay.samples_per_insert / config.learner.batch_size);
  r.learner_s = double(r.run_updates) / r.updates_per_s;
  r.actors_s = double(config.run.total_env_steps) / (r.env_steps_per_s * config.topology.actors);
  return r;
}

std::string format_bench(const RunConfig& c, const BenchResult& r) {
  std::string mlp;
  for (int h : c.learner.hidden) mlp += (mlp.empty() ? "" : "-") + std::to_string(h);
  std::string hidden = mlp;
  if (!c.learner.actor_layers.empty() || !c.learner.critic_layers.empty()) {
    hidden = "of " + std::to_string(c.learner.actor_layers.size()) + " (actor) and " +
             std::to_string(c.learner.critic_observation_layers.size() + c.learner.critic_action_layers.size() +
                            c.learner.critic_layers.size()) +
             " (critic) layers";
    if (c.learner.actor_layers.empty() || c.learner.critic_layers.empty()) hidden += ", the others MLPs " + mlp;
  }
  if (!c.learner.encoder_layers.empty()) {
    hidden += " on a shared encoder of " + std::to_string(c.learner.encoder_layers.size()) + " layers";
  }
  char buf[1024];
  std::snprintf(buf, sizeof buf,
                "%s %s, networks %s, batch %d\n"
                "  learner update     %10.1f updates/s  (%.3f ms each, one core)\n"
                "  actor env steps    %10.0f steps/s per actor (one environment, policy forward included)\n"
                "  this run           %lld updates -> %.1f s of learner time; %lld env steps over %d actors -> %.1f s if each has a core\n"
                "  bound              %s (the run takes at least %.1f s plus start-up and evaluations)\n",
                run_env_spec(c).id.c_str(), name_of(c.run.algo).c_str(), hidden.c_str(), c.learner.batch_size, r.updates_per_s,
                1e3 / r.updates_per_s, r.env_steps_per_s, static_cast<long long>(r.run_updates), r.learner_s,
                static_cast<long long>(c.run.total_env_steps), c.topology.actors, r.actors_s,
                r.learner_s >= r.actors_s ? "the learner" : "the actors", std::max(r.learner_s, r.actors_s));
  return buf;
}

}  // namespace polyak::deploy
