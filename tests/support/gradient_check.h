// What the gradient tests of common/nn share: random inputs, and the central difference
// (f(v + h) - f(v - h)) / 2h of a loss with respect to one value it reads, the reference their
// backward passes are checked against (in double, where h = 1e-6 leaves an error of about
// 1e-9 for smooth losses).
#pragma once

#include <gtest/gtest.h>

#include <Eigen/Core>

#include <cstddef>

#include "common/rng.h"

namespace polyak::test {

// rows x cols values shift + scale N(0, 1).
inline Eigen::MatrixXd random_normal(Rng& rng, Eigen::Index rows, Eigen::Index cols, double scale = 1, double shift = 0) {
  Eigen::MatrixXd m(rows, cols);
  for (Eigen::Index i = 0; i < m.size(); ++i) m.data()[i] = shift + scale * rng.normal();
  return m;
}

// `v` is restored afterwards.
template <typename Loss>
double central_difference(double& v, Loss&& loss, double h = 1e-6) {
  const double saved = v;
  v = saved + h;
  const double up = loss();
  v = saved - h;
  const double down = loss();
  v = saved;
  return (up - down) / (2 * h);
}

// Each of the n analytic derivatives against the central difference of `loss` in the value
// it belongs to (values[i]), named "<what> i" when it fails.
template <typename Loss>
void expect_central_differences(const double* analytic, double* values, std::size_t n, Loss&& loss, const char* what,
                                double tolerance = 1e-6) {
  for (std::size_t i = 0; i < n; ++i) EXPECT_NEAR(analytic[i], central_difference(values[i], loss), tolerance) << what << " " << i;
}

}  // namespace polyak::test
