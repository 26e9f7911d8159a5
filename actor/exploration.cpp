#include "actor/exploration.h"

#include <algorithm>
#include <stdexcept>
#include <string>
#include <vector>

#include "actor/noise.h"
#include "common/policy_head.h"

namespace polyak {
namespace {

// kTanh: a = clip(mu(s) + noise, -1, 1).
class NoisyAction final : public Exploration {
 public:
  explicit NoisyAction(std::unique_ptr<ActionNoise> noise)
      : noise_(std::move(noise)), eps_(size_t(noise_->dim())) {}
  void reset() override { noise_->reset(); }
  void act(std::span<const float> out, std::span<float> action) override {
    noise_->sample(eps_);
    for (size_t i = 0; i < action.size(); ++i) action[i] = std::clamp(out[i] + eps_[i], -1.0f, 1.0f);
  }

 private:
  std::unique_ptr<ActionNoise> noise_;
  std::vector<float> eps_;
};

// kTanhGaussian: a = tanh(mean + std eps), eps ~ N(0, 1) per dimension, as the learner
// samples it (learner/sac.cpp).
class PolicySample final : public Exploration {
 public:
  PolicySample(int action_dim, Rng rng) : action_dim_(size_t(action_dim)), rng_(std::move(rng)) {}
  void reset() override {}
  void act(std::span<const float> out, std::span<float> action) override {
    for (size_t i = 0; i < action.size(); ++i) {
      const double eps = rng_.normal();
      action[i] = float(tanh_gaussian::action(double(out[i]), double(out[action_dim_ + i]), eps));
    }
  }

 private:
  size_t action_dim_;
  Rng rng_;
};

// kBranchingQ: epsilon-greedy over the bins. With probability epsilon the whole action is
// uniformly random (every dimension an independent uniform bin), else every dimension takes
// its best bin (common/policy_head.h, deterministic_action).
class EpsilonGreedy final : public Exploration {
 public:
  EpsilonGreedy(PolicyHead head, double epsilon, Rng rng) : head_(head), epsilon_(epsilon), rng_(std::move(rng)) {}
  void reset() override {}
  void act(std::span<const float> out, std::span<float> action) override {
    if (rng_.uniform(0, 1) >= epsilon_) {
      deterministic_action(head_, out, action);
      return;
    }
    for (float& a : action) {
      const int j = std::min(int(rng_.uniform(0, 1) * head_.bins), head_.bins - 1);
      a = bin_value(j, head_.bins);
    }
  }

 private:
  PolicyHead head_;
  double epsilon_;
  Rng rng_;
};

}  // namespace

std::unique_ptr<Exploration> make_exploration(const RunConfig& config, int actor_id, int action_dim, Rng rng) {
  const PolicyHead head = policy_head(config);
  switch (head.kind) {
    case PolicyHead::Kind::kTanh: {
      const NoiseOptions noise{config.actor.noise, config.noise_sigma(actor_id), config.actor.noise_theta,
                               config.actor.noise_dt};
      return std::make_unique<NoisyAction>(make_noise(noise, action_dim, std::move(rng)));
    }
    case PolicyHead::Kind::kTanhGaussian:
      return std::make_unique<PolicySample>(action_dim, std::move(rng));
    case PolicyHead::Kind::kBranchingQ:
      return std::make_unique<EpsilonGreedy>(head, config.epsilon(actor_id), std::move(rng));
  }
  throw std::invalid_argument("no exploration for the policy head of run.algo " + name_of(config.run.algo));
}

}  // namespace polyak
