#include "actor/noise.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>

namespace polyak {
namespace {

void check_dim(const char* noise, int dim) {
  if (dim < 1) {
    throw std::invalid_argument(std::string(noise) + ": dim must be >= 1, got " +
                                std::to_string(dim));
  }
}

void check_sample_size(const char* noise, std::size_t got, int dim) {
  if (got != static_cast<std::size_t>(dim)) {
    throw std::invalid_argument(std::string(noise) + ": sample into " + std::to_string(got) +
                                " values, expected " + std::to_string(dim));
  }
}

}  // namespace

GaussianNoise::GaussianNoise(int dim, double sigma, Rng rng)
    : dim_(dim), sigma_(sigma), rng_(std::move(rng)) {
  check_dim("GaussianNoise", dim);
  if (!(sigma >= 0.0)) {
    throw std::invalid_argument("GaussianNoise: sigma must be >= 0, got " +
                                std::to_string(sigma));
  }
}

void GaussianNoise::sample(std::span<float> out) {
  check_sample_size("GaussianNoise", out.size(), dim_);
  for (float& v : out) v = static_cast<float>(sigma_ * rng_.normal());
}

OrnsteinUhlenbeckNoise::OrnsteinUhlenbeckNoise(int dim, const OrnsteinUhlenbeckParams& params,
                                               Rng rng)
    : params_(params), rng_(std::move(rng)) {
  check_dim("OrnsteinUhlenbeckNoise", dim);
  if (!(params.sigma >= 0.0)) {
    throw std::invalid_argument("OrnsteinUhlenbeckNoise: sigma must be >= 0, got " +
                                std::to_string(params.sigma));
  }
  if (!(params.dt > 0.0)) {
    throw std::invalid_argument("OrnsteinUhlenbeckNoise: dt must be > 0, got " +
                                std::to_string(params.dt));
  }
  const double theta_dt = params.theta * params.dt;
  if (!(theta_dt > 0.0 && theta_dt < 2.0)) {
    throw std::invalid_argument(
        "OrnsteinUhlenbeckNoise: theta * dt must be in (0, 2) for the process to revert to "
        "mu, got theta = " +
        std::to_string(params.theta) + ", dt = " + std::to_string(params.dt));
  }
  x_.assign(static_cast<std::size_t>(dim), 0.0);
}

void OrnsteinUhlenbeckNoise::reset() { std::fill(x_.begin(), x_.end(), 0.0); }

void OrnsteinUhlenbeckNoise::sample(std::span<float> out) {
  check_sample_size("OrnsteinUhlenbeckNoise", out.size(), dim());
  const double diffusion = params_.sigma * std::sqrt(params_.dt);
  for (std::size_t i = 0; i < x_.size(); ++i) {
    // SB3 OrnsteinUhlenbeckActionNoise.__call__: x_prev + theta * (mu - x_prev) * dt
    //                                             + sigma * sqrt(dt) * N(0, 1)
    x_[i] += params_.theta * (params_.mu - x_[i]) * params_.dt + diffusion * rng_.normal();
    out[i] = static_cast<float>(x_[i]);
  }
}

ZeroNoise::ZeroNoise(int dim) : dim_(dim) { check_dim("ZeroNoise", dim); }

void ZeroNoise::sample(std::span<float> out) {
  check_sample_size("ZeroNoise", out.size(), dim_);
  std::fill(out.begin(), out.end(), 0.0f);
}

std::unique_ptr<ActionNoise> make_noise(const NoiseOptions& options, int dim, Rng rng) {
  switch (options.kind) {
    case NoiseKind::kGaussian:
      return std::make_unique<GaussianNoise>(dim, options.sigma, std::move(rng));
    case NoiseKind::kOu: {
      OrnsteinUhlenbeckParams params;
      params.theta = options.theta;
      params.sigma = options.sigma;
      params.dt = options.dt;
      return std::make_unique<OrnsteinUhlenbeckNoise>(dim, params, std::move(rng));
    }
    case NoiseKind::kNone:
      return std::make_unique<ZeroNoise>(dim);
  }
  throw std::invalid_argument("noise kind " + std::to_string(int(options.kind)) + " unknown");
}

}  // namespace polyak
