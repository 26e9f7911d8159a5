// What a policy network's output means. The head comes with the algorithm
// (policy_head(config)), never with an `if` on the algorithm elsewhere: the learner
// builds the network it publishes with it, the actors read that network's output with it
// (and pick their exploration by it, actor/exploration.h), and evaluation, `polyak
// rollout` and the ONNX export take its deterministic action.
//
//   kTanh          |A| outputs, tanh: the action in [-1, 1] itself (TD3, DDPG).
//   kTanhGaussian  2|A| outputs, identity: mean and log-std of u ~ N(mean, std^2) per
//                  action dimension, the action is tanh(u); deterministic: tanh(mean) (SAC).
//   kBranchingQ    |A| bins outputs, identity: Q_d(s, j) at row d bins + j, the value of
//                  setting dimension d to bin j, bin j standing for -1 + 2j / (bins - 1);
//                  deterministic: each dimension's best bin (DQN, learner/dqn.h).
//
// A new head is one Kind and one case in each function below.
#pragma once

#include <algorithm>
#include <cmath>
#include <memory>
#include <span>
#include <vector>

#include "common/config.h"
#include "common/config_enums.h"
#include "common/nn/mlp.h"
#include "common/nn/model.h"
#include "common/space.h"

namespace polyak {

struct PolicyHead {
  enum class Kind { kTanh, kTanhGaussian, kBranchingQ };
  Kind kind = Kind::kTanh;
  int bins = 0;  // kBranchingQ: values per action dimension, >= 2; else 0

  static const PolicyHead kTanh;
  static const PolicyHead kTanhGaussian;
  static constexpr PolicyHead branching_q(int bins) { return {Kind::kBranchingQ, bins}; }
  friend bool operator==(const PolicyHead&, const PolicyHead&) = default;
};
inline constexpr PolicyHead PolicyHead::kTanh{PolicyHead::Kind::kTanh, 0};
inline constexpr PolicyHead PolicyHead::kTanhGaussian{PolicyHead::Kind::kTanhGaussian, 0};

// The head of the policy network run.algo `algo` trains; `bins` is learner.dqn_bins (used
// by kBranchingQ only).
PolicyHead policy_head(Algo algo, int bins);
inline PolicyHead policy_head(const RunConfig& config) { return policy_head(config.run.algo, config.learner.dqn_bins); }
// Output values per observation for actions of `action_dim` values.
int policy_output_size(PolicyHead head, int action_dim);
nn::Activation policy_output_activation(PolicyHead head);
// The policy network of an environment: {obs_dim, hidden..., policy_output_size}, ReLU
// hidden layers and the head's output activation, parameters zero.
nn::Mlp make_policy_network(PolicyHead head, int obs_dim, const std::vector<int>& hidden, int action_dim,
                            int max_batch);
// The shape a network sees an observation of `space` in: an image (height, width, channels;
// a 2-D Box is one channel), a frame stack of images (their frames apart: ImageShape::frames),
// else a vector (1 x 1 x n).
nn::ImageShape observation_shape(const Space& space);
// What a run's policy network is made of: learner.hidden, or learner.actor_layers (after
// learner.encoder_layers when there is a shared encoder: the actors run both as one chain).
nn::ModelSpec policy_model_spec(const RunConfig& config);
// The policy network of a head for observations of `observation`'s shape: policy_output_size
// outputs ending in the head's activation (common/nn/model.h, make_model), parameters zero.
// Throws std::invalid_argument naming what in the layers does not fit.
std::unique_ptr<nn::Model> make_policy_model(PolicyHead head, nn::ImageShape observation, const nn::ModelSpec& spec,
                                             int action_dim, int max_batch);
// The deterministic action in [-1, 1] (action_dim values) of one output column.
// Allocation-free.
// kBranchingQ: the action value of bin j of `bins`, and the best bin of dimension d in one
// output column.
float bin_value(int j, int bins);
int best_bin(const PolicyHead& head, std::span<const float> output, int d);
void deterministic_action(PolicyHead head, std::span<const float> output, std::span<float> action);
// A network with tanh output whose output is the deterministic action of `net` (a network
// of this head): a copy for kTanh; for kTanhGaussian, the same layers with only the mean
// rows of the last one, through tanh. What the ONNX export writes. kBranchingQ has none
// (an argmax is no layer of an Mlp): std::invalid_argument.
nn::Mlp deterministic_network(PolicyHead head, const nn::Mlp& net, int action_dim);

// The tanh-squashed Gaussian of SAC (Haarnoja et al. 2018, "Soft Actor-Critic", appendix C),
// per action dimension, reparameterised: u = mean + exp(l) eps with eps ~ N(0, 1) and
// l = clamp(raw log-std, kLogStdMin, kLogStdMax), a = tanh(u).
namespace tanh_gaussian {

// The log-std range of Stable-Baselines3 (stable_baselines3/sac/policies.py, LOG_STD_MIN and
// LOG_STD_MAX) and of the SAC authors' code (haarnoja/sac, gaussian_policy.py): [-20, 2].
// Outside it the clamp passes no gradient (as torch.clamp).
constexpr double kLogStdMin = -20.0;
constexpr double kLogStdMax = 2.0;

template <class T>
T clamp_log_std(T raw) {
  return std::clamp(raw, T(kLogStdMin), T(kLogStdMax));
}

// log(1 - tanh(u)^2) = 2 (log 2 - u - softplus(-2u)), which neither rounds 1 - tanh^2 to 0
// nor overflows for large |u|: the form of OpenAI Spinning Up's SAC
// (spinup/algos/pytorch/sac/core.py), from TensorFlow Probability's Tanh bijector.
template <class T>
T log_one_minus_tanh_squared(T u) {
  const T x = T(-2) * u;
  const T softplus = std::max(x, T(0)) + std::log1p(std::exp(-std::abs(x)));
  return T(2) * (T(std::log(2.0)) - u - softplus);
}

// One dimension's share of log pi(a|s) at u = mean + exp(l) eps:
// log N(u; mean, exp(l)) - log(1 - tanh(u)^2) = -eps^2/2 - l - log(2 pi)/2 - log(1 - tanh(u)^2).
template <class T>
T log_prob(T mean, T raw_log_std, T eps) {
  const T l = clamp_log_std(raw_log_std);
  const T u = mean + std::exp(l) * eps;
  return T(-0.5) * eps * eps - l - T(0.5 * std::log(2.0 * M_PI)) - log_one_minus_tanh_squared(u);
}

template <class T>
T action(T mean, T raw_log_std, T eps) {
  return std::tanh(mean + std::exp(clamp_log_std(raw_log_std)) * eps);
}

// The pathwise derivatives of log_prob (eps held fixed, as the reparameterised actor loss
// differentiates it): d/d mean = 2 a, d/d l = -1 + 2 a std eps (0 for a raw log-std
// outside the clamp range), with a = tanh(u). The Gaussian density's own terms cancel
// along u = mean + std eps but for -l; d log(1 - tanh(u)^2)/du = -2 tanh(u).
template <class T>
struct LogProbGrad {
  T d_mean;
  T d_raw_log_std;
};

template <class T>
LogProbGrad<T> log_prob_grad(T mean, T raw_log_std, T eps) {
  const T l = clamp_log_std(raw_log_std);
  const T std_dev = std::exp(l);
  const T a = std::tanh(mean + std_dev * eps);
  const bool inside = raw_log_std >= T(kLogStdMin) && raw_log_std <= T(kLogStdMax);
  return {T(2) * a, inside ? T(-1) + T(2) * a * std_dev * eps : T(0)};
}

}  // namespace tanh_gaussian
}  // namespace polyak
