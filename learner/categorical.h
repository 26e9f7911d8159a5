// Categorical return distributions on a fixed support, the pieces of a distributional
// critic (Bellemare, Dabney, Munos 2017, "A Distributional Perspective on Reinforcement
// Learning"; D4PG's critic, learner/d4pg.h): the support, the projection of a shifted and
// scaled distribution back onto it, and the softmax that turns logits into one.
//
// Distributions are columns: (atoms x batch), one per transition, like Mlp's activations.
// Nothing here allocates.
#pragma once

#include <Eigen/Core>

namespace polyak::learner {

// N atoms z_j = v_min + j (v_max - v_min) / (N - 1), j = 0..N-1. Throws
// std::invalid_argument unless atoms >= 2 and v_min < v_max (both finite).
class CategoricalSupport {
 public:
  CategoricalSupport(int atoms, float v_min, float v_max);

  int atoms() const { return int(z_.size()); }
  float v_min() const { return v_min_; }
  float v_max() const { return v_max_; }
  float delta() const { return delta_; }  // distance between neighbouring atoms
  const Eigen::VectorXf& atoms_values() const { return z_; }  // z (atoms)

 private:
  float v_min_, v_max_, delta_;
  Eigen::VectorXf z_;
};

// The categorical projection Phi of Bellemare et al. 2017, Algorithm 1: column i of `probs`
// is a distribution on the support; each atom z_j, moved to r_i + discount_i z_j and clipped
// to [v_min, v_max], gives its probability to the two atoms around it, in proportion to how
// close it lands (all of it to an atom it lands on exactly). Written into `projected`
// (atoms x batch, overwritten; it must not alias `probs`). discount 0 (a terminal
// transition) puts all mass around r_i. Each projected column sums to what its column of
// `probs` summed to. Throws std::invalid_argument on shapes that do not fit the support.
void project_onto_support(const CategoricalSupport& support, const Eigen::Ref<const Eigen::RowVectorXf>& rewards,
                          const Eigen::Ref<const Eigen::RowVectorXf>& discounts,
                          const Eigen::Ref<const Eigen::MatrixXf>& probs, Eigen::Ref<Eigen::MatrixXf> projected);

// Column-wise softmax of `logits` into `probs`, and log-softmax into `log_probs` (both the
// shape of logits), computed stably (the column's largest logit subtracted first).
void softmax_columns(const Eigen::Ref<const Eigen::MatrixXf>& logits, Eigen::Ref<Eigen::MatrixXf> probs,
                     Eigen::Ref<Eigen::MatrixXf> log_probs);

}  // namespace polyak::learner
