// The categorical projection of Bellemare et al. 2017 (Algorithm 1) against cases worked by
// hand, its conservation laws on random inputs, and the softmax beside it.
#include "learner/categorical.h"

#include <gtest/gtest.h>

#include <cmath>
#include <stdexcept>

#include "common/rng.h"

namespace polyak::learner {
namespace {

// Nine atoms -2, -1.5, ..., 2 (delta 0.5): indices 0..8, atom k at -2 + 0.5 k.
const CategoricalSupport kNine(9, -2.0f, 2.0f);

Eigen::MatrixXf project_one(const CategoricalSupport& support, float reward, float discount, const Eigen::VectorXf& p) {
  Eigen::RowVectorXf r(1), d(1);
  r[0] = reward;
  d[0] = discount;
  Eigen::MatrixXf out(support.atoms(), 1);
  project_onto_support(support, r, d, p, out);
  return out;
}

Eigen::VectorXf vec(std::initializer_list<float> values) {
  Eigen::VectorXf v(int(values.size()));
  int i = 0;
  for (const float x : values) v[i++] = x;
  return v;
}

void expect_columns_near(const Eigen::MatrixXf& got, const Eigen::VectorXf& want, float tolerance) {
  ASSERT_EQ(got.rows(), want.size());
  for (Eigen::Index k = 0; k < want.size(); ++k) EXPECT_NEAR(got(k, 0), want[k], tolerance) << "atom " << k;
}

// Mass 0.2 at -1 (atom 2), 0.5 at 0 (atom 4), 0.3 at 1 (atom 6).
const Eigen::VectorXf kThreeAtoms = vec({0, 0, 0.2f, 0, 0.5f, 0, 0.3f, 0, 0});

TEST(CategoricalSupportTest, AtomsAreEvenlySpacedFromVMinToVMax) {
  const auto& z = kNine.atoms_values();
  ASSERT_EQ(z.size(), 9);
  EXPECT_EQ(z[0], -2.0f);
  EXPECT_EQ(z[4], 0.0f);
  EXPECT_EQ(z[8], 2.0f);
  EXPECT_EQ(kNine.delta(), 0.5f);
  const CategoricalSupport wide(51, -820.0f, 0.0f);
  EXPECT_EQ(wide.atoms_values()[50], 0.0f);  // the last atom is exactly v_max
  EXPECT_NEAR(wide.atoms_values()[25], -410.0f, 1e-3f);
}

TEST(CategoricalSupportTest, RefusesFewerThanTwoAtomsAndAnEmptyRange) {
  EXPECT_THROW(CategoricalSupport(1, -1.0f, 1.0f), std::invalid_argument);
  EXPECT_THROW(CategoricalSupport(5, 1.0f, 1.0f), std::invalid_argument);
  EXPECT_THROW(CategoricalSupport(5, 2.0f, -2.0f), std::invalid_argument);
  EXPECT_THROW(CategoricalSupport(5, -INFINITY, 0.0f), std::invalid_argument);
}

TEST(CategoricalProjectionTest, AtomsThatLandExactlyOnAtomsKeepAllTheirMass) {
  // r = 0.5, discount 1: -1 -> -0.5 (atom 3), 0 -> 0.5 (atom 5), 1 -> 1.5 (atom 7).
  expect_columns_near(project_one(kNine, 0.5f, 1.0f, kThreeAtoms), vec({0, 0, 0, 0.2f, 0, 0.5f, 0, 0.3f, 0}), 1e-7f);
  // r = 0, discount 0.5: -1 -> -0.5 (atom 3), 0 -> 0 (atom 4), 1 -> 0.5 (atom 5).
  expect_columns_near(project_one(kNine, 0.0f, 0.5f, kThreeAtoms), vec({0, 0, 0, 0.2f, 0.5f, 0.3f, 0, 0, 0}), 1e-7f);
}

TEST(CategoricalProjectionTest, AnAtomBetweenTwoSplitsByDistance) {
  // r = 0.125, discount 1: each atom moves a quarter of delta up; 3/4 stays, 1/4 goes up.
  //   -1 -> -0.875: atom 2 gets 0.75 * 0.2 = 0.15, atom 3 gets 0.25 * 0.2 = 0.05
  //    0 ->  0.125: atom 4 gets 0.375, atom 5 gets 0.125
  //    1 ->  1.125: atom 6 gets 0.225, atom 7 gets 0.075
  expect_columns_near(project_one(kNine, 0.125f, 1.0f, kThreeAtoms), vec({0, 0, 0.15f, 0.05f, 0.375f, 0.125f, 0.225f, 0.075f, 0}),
                      1e-7f);
  // r = 0.2 (b = 2.4, 4.4, 6.4): 0.6 of each mass stays, 0.4 goes up.
  expect_columns_near(project_one(kNine, 0.2f, 1.0f, kThreeAtoms), vec({0, 0, 0.12f, 0.08f, 0.3f, 0.2f, 0.18f, 0.12f, 0}), 1e-6f);
  // r = -0.1, discount 0.9: -1 -> -1.0 (atom 2 exactly), 0 -> -0.1 (b = 3.8: 0.2 to atom 3,
  // 0.8 to atom 4), 1 -> 0.8 (b = 5.6: 0.4 to atom 5, 0.6 to atom 6).
  expect_columns_near(project_one(kNine, -0.1f, 0.9f, kThreeAtoms), vec({0, 0, 0.2f, 0.1f, 0.4f, 0.12f, 0.18f, 0, 0}), 1e-6f);
}

TEST(CategoricalProjectionTest, ReturnsOutsideTheSupportAreClippedToItsEnds) {
  // p_k = (k + 1) / 45 on all nine atoms.
  Eigen::VectorXf p(9);
  for (int k = 0; k < 9; ++k) p[k] = float(k + 1) / 45.0f;
  // r = +3: -2 -> 1 (atom 6), -1.5 -> 1.5 (atom 7), -1 -> 2 (atom 8), everything above 2 is
  // clipped to 2 (atom 8): 3 + ... + 9 = 42 of 45.
  expect_columns_near(project_one(kNine, 3.0f, 1.0f, p), vec({0, 0, 0, 0, 0, 0, 1 / 45.0f, 2 / 45.0f, 42 / 45.0f}), 1e-6f);
  // r = -3: 2 -> -1 (atom 2), 1.5 -> -1.5 (atom 1), the rest at or below -2 (atom 0): 28 of 45.
  expect_columns_near(project_one(kNine, -3.0f, 1.0f, p), vec({28 / 45.0f, 8 / 45.0f, 9 / 45.0f, 0, 0, 0, 0, 0, 0}), 1e-6f);
  // Both ends at once: r = 0, discount 2 stretches [-2, 2] to [-4, 4]; -1 -> -2 and 1 -> 2
  // exactly, and -0.5 -> -1, 0 -> 0, 0.5 -> 1 stay on atoms 2, 4, 6.
  expect_columns_near(project_one(kNine, 0.0f, 2.0f, p),
                      vec({(1 + 2 + 3) / 45.0f, 0, 4 / 45.0f, 0, 5 / 45.0f, 0, 6 / 45.0f, 0, (7 + 8 + 9) / 45.0f}), 1e-6f);
}

TEST(CategoricalProjectionTest, ATerminalTransitionPutsAllMassAroundTheReward) {
  // discount 0: every atom lands on r, whatever the distribution was.
  expect_columns_near(project_one(kNine, -1.0f, 0.0f, kThreeAtoms), vec({0, 0, 1, 0, 0, 0, 0, 0, 0}), 1e-7f);
  // r = 0.3: b = 4.6, so 0.4 to atom 4 (0) and 0.6 to atom 5 (0.5).
  expect_columns_near(project_one(kNine, 0.3f, 0.0f, kThreeAtoms), vec({0, 0, 0, 0, 0.4f, 0.6f, 0, 0, 0}), 1e-6f);
  // A reward beyond the support counts as its end.
  expect_columns_near(project_one(kNine, 7.0f, 0.0f, kThreeAtoms), vec({0, 0, 0, 0, 0, 0, 0, 0, 1}), 1e-7f);
  expect_columns_near(project_one(kNine, -7.0f, 0.0f, kThreeAtoms), vec({1, 0, 0, 0, 0, 0, 0, 0, 0}), 1e-7f);
}

TEST(CategoricalProjectionTest, EveryProjectedColumnSumsToOneAndKeepsTheShiftedMean) {
  Rng rng(42);
  for (int trial = 0; trial < 50; ++trial) {
    const int atoms = 2 + int(rng.uniform(0, 100));
    const float v_min = float(rng.uniform(-1000, 0)), v_max = v_min + float(rng.uniform(0.1, 1000));
    const CategoricalSupport support(atoms, v_min, v_max);
    const int batch = 16;
    Eigen::MatrixXf p(atoms, batch), out(atoms, batch);
    Eigen::RowVectorXf r(batch), d(batch);
    for (int i = 0; i < batch; ++i) {
      for (int k = 0; k < atoms; ++k) p(k, i) = float(rng.uniform(0, 1));
      p.col(i) /= p.col(i).sum();
      r[i] = float(rng.uniform(-1.5, 1.5)) * (v_max - v_min);  // often far outside
      d[i] = i % 4 == 0 ? 0.0f : float(rng.uniform(0, 1));
    }
    project_onto_support(support, r, d, p, out);
    for (int i = 0; i < batch; ++i) {
      SCOPED_TRACE("trial " + std::to_string(trial) + " column " + std::to_string(i));
      EXPECT_NEAR(out.col(i).sum(), 1.0f, 1e-5f);
      EXPECT_GE(out.col(i).minCoeff(), 0.0f);
    }
  }
  // Without clipping, the projection moves the mean exactly as the target does: linear
  // interpolation between neighbouring atoms keeps sum_k m_k z_k = r + discount sum_j p_j z_j.
  const CategoricalSupport support(51, -10.0f, 10.0f);
  Eigen::MatrixXf p = Eigen::MatrixXf::Zero(51, 1), out(51, 1);
  for (int k = 15; k < 36; ++k) p(k, 0) = float(k % 5 + 1);  // mass on [-4, 4] only
  p /= p.sum();
  Eigen::RowVectorXf r(1), d(1);
  r[0] = 1.37f;
  d[0] = 0.93f;
  project_onto_support(support, r, d, p, out);
  const auto& z = support.atoms_values();
  EXPECT_NEAR(z.dot(out.col(0)), r[0] + d[0] * z.dot(p.col(0)), 1e-4f);
}

TEST(CategoricalProjectionTest, RefusesShapesThatDoNotFitTheSupport) {
  Eigen::RowVectorXf r = Eigen::RowVectorXf::Zero(2), d = Eigen::RowVectorXf::Zero(2);
  Eigen::MatrixXf p = Eigen::MatrixXf::Constant(8, 2, 0.125f), out(9, 2);
  EXPECT_THROW(project_onto_support(kNine, r, d, p, out), std::invalid_argument);  // 8 atoms in, 9 in the support
}

TEST(SoftmaxColumnsTest, GivesDistributionsAndTheirLogarithmsEvenForHugeLogits) {
  Eigen::MatrixXf logits(3, 3);
  logits << 0, 1000, -5,  //
      1, 1000, -5,        //
      2, -1000, -5;
  Eigen::MatrixXf p(3, 3), logp(3, 3);
  softmax_columns(logits, p, logp);
  const double e = std::exp(1.0), sum = 1 + e + e * e;
  EXPECT_NEAR(p(0, 0), 1 / sum, 1e-6);
  EXPECT_NEAR(p(2, 0), e * e / sum, 1e-6);
  EXPECT_NEAR(p(0, 1), 0.5f, 1e-6f);  // two equal huge logits, no overflow
  EXPECT_NEAR(p(2, 1), 0.0f, 1e-6f);
  EXPECT_NEAR(p(1, 2), 1 / 3.0f, 1e-6f);
  for (int i = 0; i < 3; ++i) EXPECT_NEAR(p.col(i).sum(), 1.0f, 1e-6f);
  EXPECT_NEAR(logp(0, 0), -std::log(sum), 1e-5);
  EXPECT_NEAR(logp(2, 1), -2000.0f - std::log(2.0f), 1e-2f);  // finite where p underflows to 0
}

}  // namespace
}  // namespace polyak::learner
