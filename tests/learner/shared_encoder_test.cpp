// A shared encoder in front of TD3 (learner/shared_encoder.h): the gradient the encoder gets
// is that of the critics' loss, against central finite differences of that loss, also when
// the actor is updated in the same step (its gradient stops at the encoder's output); the
// policy the actors run is the encoder then the actor; through it a convolutional encoder
// with batch normalisation learns an image bandit; an update allocates nothing; its state
// goes through a checkpoint and the restored copy continues exactly as the original.
#include "learner/shared_encoder.h"

#include <gtest/gtest.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <memory>
#include <string>
#include <vector>

#include "common/nn/network.h"
#include "common/rng.h"
#include "learner/checkpoint.h"
#include "learner/td3.h"
#include "tests/support/allocation_counter.h"
#include "tests/support/image_bandit.h"

namespace polyak::learner {
namespace {

namespace fs = std::filesystem;

struct Nets {
  nn::ImageShape image;
  std::vector<std::string> encoder, actor, critic_observation, critic;
  int batch_size = 8;
  int policy_delay = 2;
  double lr = 1e-3;
};

std::unique_ptr<nn::Model> make_encoder(const Nets& s, uint64_t seed) {
  auto encoder = nn::make_chain(s.image, nn::parse_layers(s.encoder), s.batch_size);
  Rng rng(seed);
  encoder->init(rng, std::nullopt);
  return encoder;
}

std::unique_ptr<SharedEncoder> make(const Nets& s, std::unique_ptr<nn::Model> encoder, uint64_t seed) {
  const auto encoder_layers = nn::parse_layers(s.encoder);
  const nn::ImageShape features = nn::output_shape(s.image, encoder_layers);
  Td3Options o;
  o.obs_dim = features.size();
  o.action_dim = 1;
  o.hidden = {8};
  o.layers.observation = features;
  o.layers.actor = nn::parse_layers(s.actor);
  o.layers.critic_observation = nn::parse_layers(s.critic_observation);
  o.layers.critic = nn::parse_layers(s.critic);
  o.layers.encoded = true;
  o.batch_size = s.batch_size;
  o.policy_delay = s.policy_delay;
  o.actor_lr = o.critic_lr = s.lr;
  o.target_noise = 0;
  o.seed = seed;
  std::vector<nn::LayerSpec> chain = encoder_layers;
  for (const auto& l : o.layers.actor) chain.push_back(l);
  auto policy = nn::make_model({{}, chain}, s.image, 1, nn::Activation::kTanh, 1);
  return std::make_unique<SharedEncoder>(std::move(encoder), std::make_unique<Td3>(o), std::move(policy), s.lr, 1,
                                         s.batch_size);
}

replay::Batch random_batch(const Nets& s, Rng& rng, float discount) {
  replay::Batch b(s.image.size(), 1, s.batch_size);
  for (Eigen::Index j = 0; j < b.obs.cols(); ++j) {
    for (Eigen::Index i = 0; i < b.obs.rows(); ++i) {
      b.obs(i, j) = float(rng.uniform(0, 255));
      b.next_obs(i, j) = float(rng.uniform(0, 255));
    }
    b.actions(0, j) = float(rng.uniform(-1, 1));
    b.rewards[j] = float(rng.normal());
    b.discounts[j] = discount;
  }
  return b;
}

// With no bootstrap (discount 0) the target is the reward, so the critics' loss is a
// function of the encoder's parameters through E(s) alone, which finite differences see.
void expect_encoder_gradient_is_the_critic_loss(int policy_delay) {
  const Nets s{.image = {6, 6, 1},
               .encoder = {"pixels", "conv2d(2, kernel 3, stride 1)", "tanh", "flatten"},
               .actor = {"dense(8)", "tanh", "dense(out)", "tanh"},
               .policy_delay = policy_delay};
  Rng rng(3);
  const replay::Batch batch = random_batch(s, rng, 0.0f);
  auto model = make(s, make_encoder(s, 11), 7);
  (void)model->update(batch);
  const std::vector<float> grads(model->encoder().grads().begin(), model->encoder().grads().end());
  ASSERT_EQ(grads.size(), 20u);
  float largest = 0;
  for (float g : grads) largest = std::max(largest, std::abs(g));
  ASSERT_GT(largest, 1e-4f);
  // Sum over the twin critics of each one's loss (stats.critic_loss is their mean).
  auto loss = [&](std::size_t k, float delta) {
    auto encoder = make_encoder(s, 11);
    encoder->params()[k] += delta;
    return 2.0 * make(s, std::move(encoder), 7)->update(batch).critic_loss;
  };
  constexpr float kStep = 1e-2f;
  for (std::size_t k = 0; k < grads.size(); ++k) {
    const double numeric = (loss(k, kStep) - loss(k, -kStep)) / (2.0 * kStep);
    EXPECT_NEAR(grads[k], numeric, 0.02 * largest + 1e-4) << "encoder parameter " << k;
  }
}

TEST(SharedEncoderTest, TheEncoderGetsTheCriticsLossGradient) { expect_encoder_gradient_is_the_critic_loss(2); }

TEST(SharedEncoderTest, TheActorsUpdateInTheSameStepDoesNotReachTheEncoder) { expect_encoder_gradient_is_the_critic_loss(1); }

TEST(SharedEncoderTest, ThePolicyIsTheEncoderThenTheActor) {
  const Nets s{.image = {6, 6, 2},
               .encoder = {"pixels", "conv2d(3, kernel 3, stride 1)", "batch_norm", "relu", "flatten"},
               .actor = {"dense(8)", "layer_norm", "tanh", "dense(out)", "tanh"},
               .critic_observation = {"dense(8)", "relu"},
               .critic = {"dense(8)", "relu", "dense(out)"}};
  Rng rng(4);
  auto model = make(s, make_encoder(s, 12), 8);
  for (int i = 0; i < 5; ++i) (void)model->update(random_batch(s, rng, 0.9f));  // moves BatchNorm's statistics too
  const replay::Batch probe = random_batch(s, rng, 0.9f);
  auto encoder = model->encoder().clone();
  auto actor = model->rule().policy().clone();
  auto policy = model->policy().clone();
  const Eigen::MatrixXf h = encoder->forward(probe.obs.leftCols(1), nn::Mode::kEval);
  const Eigen::MatrixXf by_parts = actor->forward(h, nn::Mode::kEval);
  const Eigen::MatrixXf whole = policy->forward(probe.obs.leftCols(1), nn::Mode::kEval);
  EXPECT_EQ(whole, by_parts);
  EXPECT_EQ(policy->params().size(), encoder->params().size() + actor->params().size());
}

// The Td3Test image bandit (an 8 x 8 frame, dark but for one bright column x, best action
// a*(x) = 0.8 (x - 3.5) / 3.5) with the convolution in the shared encoder: the actor learns
// it on features only the critic's loss trained, and the policy acts on it in eval mode.
TEST(SharedEncoderTest, AConvolutionalEncoderTrainedByTheCriticLearnsAnImageBandit) {
  const Nets s{.image = {8, 8, 1},
               .encoder = {"pixels", "conv2d(8, kernel 3, stride 1)", "batch_norm", "relu", "flatten"},
               .actor = {"dense(32)", "batch_norm", "relu", "dense(out)", "tanh"},
               .critic_observation = {"dense(32)", "relu"},
               .critic = {"dense(32)", "relu", "dense(out)"},
               .batch_size = 64,
               .lr = 3e-3};
  auto model = make(s, make_encoder(s, 13), 5);
  auto mean_error = [&](float* worst) {
    auto policy = model->policy().clone();
    Eigen::MatrixXf in(test::kBanditPixels, 1);
    double total = 0;
    *worst = 0;
    for (int x = 0; x < 8; ++x) {
      test::bandit_frame(x, in.data());
      const float error = std::abs(policy->forward(in, nn::Mode::kEval)(0, 0) - test::bandit_best(x));
      *worst = std::max(*worst, error);
      total += error;
    }
    return total / 8;
  };
  float worst = 0;
  EXPECT_GT(mean_error(&worst), 0.3);  // untrained (outputs near 0: 0.46)
  Rng rng(5);
  replay::Batch b(test::kBanditPixels, 1, s.batch_size);
  for (int step = 0; step < 4000; ++step) {
    test::fill_bandit_batch(b, rng);
    (void)model->update(b);
  }
  // Trained: within 0.1 on average and 0.25 at every column (two seeds: 0.031 and 0.058 on
  // average, 0.076 and 0.198 at worst).
  EXPECT_LT(mean_error(&worst), 0.1);
  EXPECT_LT(worst, 0.25f);
}

// The hot loop allocates nothing: encoding both observations, the rule's update, the
// encoder's backward and Adam step, and the policy's refresh for publishing.
TEST(SharedEncoderTest, AnUpdateAndThePolicysRefreshAllocateNothing) {
  const Nets s{.image = {12, 12, 1, 3},
               .encoder = {"pixels", "conv2d(4, kernel 4, stride 4)", "relu", "conv2d(8, kernel 3, stride 1)", "relu",
                           "flatten"},
               .actor = {"dense(16)", "layer_norm", "tanh", "dense(out)", "tanh"},
               .critic_observation = {"dense(16)", "layer_norm", "tanh"},
               .critic = {"dense(16)", "relu", "dense(out)"},
               .batch_size = 32,
               .policy_delay = 2};
  Rng rng(7);
  auto model = make(s, make_encoder(s, 15), 10);
  const replay::Batch b = random_batch(s, rng, 0.9f);
  (void)model->update(b);
  (void)model->policy();
  AllocationCounter counter;
  for (int i = 0; i < 4; ++i) {
    (void)model->update(b);  // delayed and not
    (void)model->policy();
  }
  EXPECT_EQ(counter.count(), 0);
}

TEST(SharedEncoderTest, ARestoredCheckpointContinuesExactlyAsTheOriginal) {
  const Nets s{.image = {6, 6, 1},
               .encoder = {"pixels", "conv2d(2, kernel 3, stride 1)", "relu", "flatten"},
               .actor = {"dense(8)", "relu", "dense(out)", "tanh"}};
  Rng rng(6);
  auto original = make(s, make_encoder(s, 14), 9);
  for (int i = 0; i < 3; ++i) (void)original->update(random_batch(s, rng, 0.9f));
  const fs::path dir = fs::temp_directory_path() / ("polyak-shared-encoder-" + std::to_string(::getpid()));
  fs::remove_all(dir);
  save_checkpoint(dir.string(), *original, {.env_id = "none", .algo = "td3"});
  auto restored = make(s, make_encoder(s, 99), 98);  // other initial weights
  (void)load_checkpoint(dir.string(), *restored);
  fs::remove_all(dir);
  EXPECT_EQ(restored->updates(), 3u);
  for (int i = 0; i < 3; ++i) {
    const replay::Batch b = random_batch(s, rng, 0.9f);
    EXPECT_EQ(original->update(b).critic_loss, restored->update(b).critic_loss) << "update " << i;
  }
  const auto a = original->policy().params(), b = restored->policy().params();
  EXPECT_TRUE(std::equal(a.begin(), a.end(), b.begin(), b.end()));
}

}  // namespace
}  // namespace polyak::learner
