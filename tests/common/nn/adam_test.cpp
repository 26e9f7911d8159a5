#include "common/nn/adam.h"

#include <gtest/gtest.h>

#include <stdexcept>
#include <vector>

namespace polyak::nn {
namespace {

// Three parameters through three steps with lr 0.1, betas (0.9, 0.999), eps 1e-8.
// Parameter 0 sees gradients 2, -1, 0.5; parameter 1 always 0; parameter 2 -0.1, -0.1, 0.3.
constexpr AdamOptions kOptions{.learning_rate = 0.1, .beta1 = 0.9, .beta2 = 0.999,
                               .epsilon = 1e-8};
const std::vector<std::vector<float>> kGrads = {
    {2.0f, 0.0f, -0.1f}, {-1.0f, 0.0f, -0.1f}, {0.5f, 0.0f, 0.3f}};
constexpr float kTol = 1e-6f;

TEST(AdamTest, MatchesHandComputedSteps) {
  Adam adam(3, kOptions);
  std::vector<float> p = {1.0f, -0.5f, 0.0f};

  // Step 1: 1 - b1 = 0.1, 1 - b2 = 0.001.
  //   p0: m = 0.1 * 2 = 0.2, v = 0.001 * 4 = 0.004, m-hat = 2, v-hat = 4,
  //       p = 1 - 0.1 * 2 / (2 + 1e-8) = 0.9.
  //   p1: g = 0 keeps m = v = 0, and 0 / (0 + eps) = 0: p stays -0.5.
  //   p2: m = -0.01, v = 1e-5, m-hat = -0.1, v-hat = 0.01, p = 0 + 0.1 * 0.1 / 0.1 = 0.1.
  adam.step(p, kGrads[0]);
  EXPECT_EQ(adam.step_count(), 1);
  EXPECT_NEAR(p[0], 0.9f, kTol);
  EXPECT_EQ(p[1], -0.5f);
  EXPECT_NEAR(p[2], 0.1f, kTol);
  EXPECT_NEAR(adam.first_moment()[0], 0.2f, kTol);
  EXPECT_NEAR(adam.second_moment()[0], 0.004f, kTol);

  // Step 2: 1 - b1^2 = 0.19, 1 - b2^2 = 0.001999.
  //   p0: m = 0.9 * 0.2 + 0.1 * -1 = 0.08, v = 0.999 * 0.004 + 0.001 * 1 = 0.004996,
  //       m-hat = 0.421052632, v-hat = 2.499249625, sqrt = 1.580901523,
  //       p = 0.9 - 0.1 * 0.421052632 / 1.580901523 = 0.9 - 0.026633704 = 0.873366296.
  //   p2: m = -0.019, v = 1.999e-5, m-hat = -0.1, v-hat = 0.01: p = 0.1 + 0.1 = 0.2.
  adam.step(p, kGrads[1]);
  EXPECT_EQ(adam.step_count(), 2);
  EXPECT_NEAR(p[0], 0.873366296f, kTol);
  EXPECT_EQ(p[1], -0.5f);
  EXPECT_NEAR(p[2], 0.2f, kTol);

  // Step 3: 1 - b1^3 = 0.271, 1 - b2^3 = 0.002997001.
  //   p0: m = 0.072 + 0.05 = 0.122, v = 0.004991004 + 0.00025 = 0.005241004,
  //       m-hat = 0.450184502, v-hat = 1.748749500, sqrt = 1.322402926,
  //       p = 0.873366296 - 0.034042915 = 0.839323381.
  //   p2: m = -0.0171 + 0.03 = 0.0129, v = 1.997001e-5 + 9e-5 = 1.0997001e-4,
  //       m-hat = 0.047601476, v-hat = 0.036693351, sqrt = 0.191555086,
  //       p = 0.2 - 0.024850019 = 0.175149981.
  adam.step(p, kGrads[2]);
  EXPECT_EQ(adam.step_count(), 3);
  EXPECT_NEAR(p[0], 0.839323381f, kTol);
  EXPECT_EQ(p[1], -0.5f);
  EXPECT_NEAR(p[2], 0.175149981f, kTol);
  EXPECT_NEAR(adam.first_moment()[2], 0.0129f, kTol);
  EXPECT_NEAR(adam.second_moment()[2], 1.0997001e-4f, 1e-9f);
}

TEST(AdamTest, RestoredStateContinuesIdentically) {
  Adam original(3, kOptions);
  std::vector<float> p = {1.0f, -0.5f, 0.0f};
  original.step(p, kGrads[0]);
  original.step(p, kGrads[1]);

  // A checkpoint: the step count, both moments and the parameters.
  const std::vector<float> m(original.first_moment().begin(), original.first_moment().end());
  const std::vector<float> v(original.second_moment().begin(), original.second_moment().end());
  std::vector<float> p_restored = p;
  Adam restored(3, kOptions);
  restored.restore(original.step_count(), m, v);

  original.step(p, kGrads[2]);
  restored.step(p_restored, kGrads[2]);
  EXPECT_EQ(p, p_restored);  // bit-identical
  EXPECT_EQ(restored.step_count(), 3);
}

TEST(AdamTest, DefaultsArePyTorchs) {
  const AdamOptions o;
  EXPECT_EQ(o.learning_rate, 1e-3);
  EXPECT_EQ(o.beta1, 0.9);
  EXPECT_EQ(o.beta2, 0.999);
  EXPECT_EQ(o.epsilon, 1e-8);
}

TEST(AdamTest, StepRefusesSpansOfAnotherSize) {
  Adam adam(3);
  std::vector<float> p(3), g(2);
  EXPECT_THROW(adam.step(p, g), std::invalid_argument);
  EXPECT_EQ(adam.step_count(), 0);  // a refused step is not counted
}

TEST(AdamTest, RestoreRefusesInconsistentState) {
  Adam adam(2);
  const std::vector<float> two(2, 0.0f), one(1, 0.0f), negative = {0.0f, -1.0f};
  EXPECT_THROW(adam.restore(1, one, two), std::invalid_argument);
  EXPECT_THROW(adam.restore(-1, two, two), std::invalid_argument);
  EXPECT_THROW(adam.restore(1, two, negative), std::invalid_argument);
  EXPECT_NO_THROW(adam.restore(1, two, two));
}

TEST(AdamTest, ConstructorRefusesOptionsOutsideTheirRanges) {
  EXPECT_THROW(Adam(3, {.learning_rate = -1.0}), std::invalid_argument);
  EXPECT_THROW(Adam(3, {.beta1 = 1.0}), std::invalid_argument);
  EXPECT_THROW(Adam(3, {.beta2 = -0.1}), std::invalid_argument);
  EXPECT_THROW(Adam(3, {.epsilon = -1e-8}), std::invalid_argument);
  EXPECT_THROW(Adam(-1), std::invalid_argument);
}

TEST(AdamTest, HandlesSizesThatAreNotAMultipleOfItsChunk) {
  // 5000 is no multiple of a power-of-two chunk: every parameter, in the ragged last chunk
  // too, takes the first step p -= lr * sign(g) (m-hat = g, v-hat = g^2 at t = 1).
  Adam adam(5000, {.learning_rate = 0.5});
  std::vector<float> p(5000, 1.0f), g(5000, 3.0f);
  adam.step(p, g);
  for (float x : p) ASSERT_NEAR(x, 0.5f, 1e-6f);
}

}  // namespace
}  // namespace polyak::nn
