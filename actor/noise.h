// Exploration noise added to the actor's action, in units of the normalised action range
// [-1, 1]: the caller scales it to the environment's bounds (and clips the sum).
#pragma once

#include <memory>
#include <span>
#include <string>
#include <vector>

#include "common/config_enums.h"
#include "common/rng.h"

namespace polyak {

// One noise process per actor. Not thread-safe.
class ActionNoise {
 public:
  virtual ~ActionNoise() = default;
  // Called at the start of every episode.
  virtual void reset() = 0;
  // Writes dim() values. Allocation-free; throws std::invalid_argument on a span of the
  // wrong size.
  virtual void sample(std::span<float> out) = 0;
  virtual int dim() const = 0;
};

// Independent N(0, sigma^2) per dimension and step (TD3, Fujimoto et al. 2018, uses
// sigma = 0.1). Throws std::invalid_argument if dim < 1 or sigma < 0.
class GaussianNoise final : public ActionNoise {
 public:
  GaussianNoise(int dim, double sigma, Rng rng);
  void reset() override {}
  void sample(std::span<float> out) override;
  int dim() const override { return dim_; }

 private:
  int dim_;
  double sigma_;
  Rng rng_;
};

// Parameters of the Ornstein-Uhlenbeck process; the defaults are DDPG's (Lillicrap et al.
// 2015, "Continuous control with deep reinforcement learning", section 7: theta = 0.15,
// sigma = 0.2) with Stable-Baselines3's dt = 1e-2 (OrnsteinUhlenbeckActionNoise), which is
// a property of the noise process, not the environment's time step.
struct OrnsteinUhlenbeckParams {
  double theta = 0.15;  // mean reversion rate
  double sigma = 0.2;   // diffusion, normalised action units
  double dt = 1e-2;     // discretisation step
  double mu = 0.0;      // the mean the process reverts to
};

// The Ornstein-Uhlenbeck process, discretised with Euler-Maruyama as SB3 does:
//   x <- x + theta * (mu - x) * dt + sigma * sqrt(dt) * N(0, 1),  sample() returns the new x.
// reset() sets x back to x0 = 0 (SB3's default initial_noise). With a = 1 - theta * dt the
// recursion is x' = a x + sigma sqrt(dt) e, whose stationary variance is
// sigma^2 dt / (1 - a^2) = sigma^2 / (2 theta - theta^2 dt) (the continuous process has
// sigma^2 / (2 theta)). Throws std::invalid_argument if dim < 1, sigma < 0, dt <= 0, or
// theta * dt is outside (0, 2) (the recursion would not revert to mu).
class OrnsteinUhlenbeckNoise final : public ActionNoise {
 public:
  OrnsteinUhlenbeckNoise(int dim, const OrnsteinUhlenbeckParams& params, Rng rng);
  void reset() override;
  void sample(std::span<float> out) override;
  int dim() const override { return static_cast<int>(x_.size()); }

 private:
  OrnsteinUhlenbeckParams params_;
  Rng rng_;
  std::vector<double> x_;  // the process state, kept in double between steps
};

// No exploration: writes zeros (for evaluation, or actor.noise = "none").
class ZeroNoise final : public ActionNoise {
 public:
  explicit ZeroNoise(int dim);
  void reset() override {}
  void sample(std::span<float> out) override;
  int dim() const override { return dim_; }

 private:
  int dim_;
};

// What the configuration says about exploration noise; the defaults are the papers'.
struct NoiseOptions {
  NoiseKind kind = NoiseKind::kGaussian;
  double sigma = 0.1;             // std (gaussian) or diffusion (ou), normalised action units
  double theta = 0.15;            // ou only: mean reversion rate (Lillicrap et al. 2015)
  double dt = 1e-2;               // ou only: time step of the discretisation (SB3's default)
};

// The noise `options` describe, for actions of `dim` values (OU reverts to mu = 0). Throws
// std::invalid_argument saying which parameter is out of range.
std::unique_ptr<ActionNoise> make_noise(const NoiseOptions& options, int dim, Rng rng);

}  // namespace polyak
