#include "learner/categorical.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>

namespace polyak::learner {

CategoricalSupport::CategoricalSupport(int atoms, float v_min, float v_max)
    : v_min_(v_min), v_max_(v_max), delta_(0) {
  if (atoms < 2) throw std::invalid_argument("a categorical support needs at least 2 atoms, got " + std::to_string(atoms));
  if (!std::isfinite(v_min) || !std::isfinite(v_max) || !(v_min < v_max)) {
    throw std::invalid_argument("a categorical support needs finite v_min < v_max, got [" + std::to_string(v_min) + ", " +
                                std::to_string(v_max) + "]");
  }
  delta_ = (v_max - v_min) / float(atoms - 1);
  z_.resize(atoms);
  // Each atom from its index (not by accumulating delta), and the last exactly v_max.
  for (int j = 0; j < atoms; ++j) z_[j] = float(double(v_min) + double(j) * (double(v_max) - double(v_min)) / double(atoms - 1));
  z_[atoms - 1] = v_max;
}

void project_onto_support(const CategoricalSupport& support, const Eigen::Ref<const Eigen::RowVectorXf>& rewards,
                          const Eigen::Ref<const Eigen::RowVectorXf>& discounts,
                          const Eigen::Ref<const Eigen::MatrixXf>& probs, Eigen::Ref<Eigen::MatrixXf> projected) {
  const int n = support.atoms();
  const Eigen::Index batch = probs.cols();
  if (probs.rows() != n || projected.rows() != n || projected.cols() != batch || rewards.size() != batch ||
      discounts.size() != batch) {
    throw std::invalid_argument("project_onto_support: shapes do not fit a support of " + std::to_string(n) + " atoms");
  }
  const double v_min = support.v_min(), v_max = support.v_max();
  const double width = v_max - v_min;
  const Eigen::VectorXf& z = support.atoms_values();
  projected.setZero();
  for (Eigen::Index i = 0; i < batch; ++i) {
    for (int j = 0; j < n; ++j) {
      const double moved = std::clamp(double(rewards[i]) + double(discounts[i]) * double(z[j]), v_min, v_max);
      // Position on the atom grid, b in [0, n - 1]; it splits between floor(b) and the next.
      const double b = std::clamp((moved - v_min) / width * double(n - 1), 0.0, double(n - 1));
      const int lower = std::min(int(std::floor(b)), n - 1);
      const double upper_share = b - double(lower);
      const float p = probs(j, i);
      projected(lower, i) += float(double(p) * (1.0 - upper_share));
      if (upper_share > 0) projected(lower + 1, i) += float(double(p) * upper_share);
    }
  }
}

void softmax_columns(const Eigen::Ref<const Eigen::MatrixXf>& logits, Eigen::Ref<Eigen::MatrixXf> probs,
                     Eigen::Ref<Eigen::MatrixXf> log_probs) {
  if (probs.rows() != logits.rows() || probs.cols() != logits.cols() || log_probs.rows() != logits.rows() ||
      log_probs.cols() != logits.cols()) {
    throw std::invalid_argument("softmax_columns: probs and log_probs must have the shape of logits");
  }
  for (Eigen::Index i = 0; i < logits.cols(); ++i) {
    const float largest = logits.col(i).maxCoeff();
    log_probs.col(i) = logits.col(i).array() - largest;
    const float log_sum = std::log(log_probs.col(i).array().exp().sum());
    log_probs.col(i).array() -= log_sum;
    probs.col(i) = log_probs.col(i).array().exp();
  }
}

}  // namespace polyak::learner
