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

}  // namespace

std::unique_ptr<Exploration> make_exploration(const RunConfig& config, int actor_id, int action_dim, Rng rng) {
  switch (policy_head(config.run.algo)) {
    case PolicyHead::kTanh: {
      const NoiseOptions noise{config.actor.noise, config.noise_sigma(actor_id), config.actor.noise_theta,
                               config.actor.noise_dt};
      return std::make_unique<NoisyAction>(make_noise(noise, action_dim, std::move(rng)));
    }
    case PolicyHead::kTanhGaussian:
      return std::make_unique<PolicySample>(action_dim, std::move(rng));
  }
  throw std::invalid_argument("no exploration for the policy head of run.algo " + name_of(config.run.algo));
}

}  // namespace polyak
