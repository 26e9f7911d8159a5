// Models and critic models (common/nn/model.h, critic_model.h): what make_model and
// make_critic build and refuse, the names of their tensors, and that the tensors, target
// following and swaps carry BatchNorm's running statistics along with the parameters.
#include "common/nn/model.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <capnp/message.h>

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>
#include <vector>

#include "common/bus.h"
#include "common/config.h"
#include "common/nn/critic_model.h"
#include "common/nn/joined_network.h"
#include "common/nn/mlp.h"
#include "common/nn/tensor_io.h"
#include "common/policy_head.h"
#include "common/rng.h"
#include "tests/support/gradient_check.h"

namespace polyak::nn {
namespace {

using ::testing::HasSubstr;

std::vector<LayerSpec> layers(std::initializer_list<const char*> texts) {
  std::vector<LayerSpec> out;
  for (const char* t : texts) out.push_back(parse_layer(t));
  return out;
}

// A small pixel actor: the document's pattern (conv, batch norm, dense, a tanh output).
std::vector<LayerSpec> pixel_actor() {
  return layers({"pixels", "conv2d(4, kernel 3, stride 2)", "batch_norm", "relu", "flatten", "dense(16)", "batch_norm",
                 "relu", "dense(out)", "tanh"});
}

const ImageShape kImage{9, 9, 2};

std::string refusal(auto&& make) {
  try {
    make();
  } catch (const std::invalid_argument& e) {
    return e.what();
  }
  return "(nothing refused)";
}

TEST(ModelTest, HiddenSizesMakeTheMlpAndLayersMakeTheirChainWithTheOutputSizeGiven) {
  auto mlp = make_model({{32, 16}, {}}, {1, 1, 5}, 3, Activation::kTanh, 4);
  ASSERT_NE(dynamic_cast<Mlp*>(mlp.get()), nullptr);
  EXPECT_EQ(dynamic_cast<Mlp&>(*mlp).layer_sizes(), (std::vector<int>{5, 32, 16, 3}));
  EXPECT_EQ(mlp->spec().hidden, (std::vector<int>{32, 16}));
  EXPECT_TRUE(mlp->state().empty());

  auto net = make_model({{}, pixel_actor()}, kImage, 2, Activation::kTanh, 4);
  EXPECT_EQ(dynamic_cast<Mlp*>(net.get()), nullptr);
  EXPECT_EQ(net->input_size(), 9 * 9 * 2);
  EXPECT_EQ(net->output_size(), 2);
  // conv 4 x (3*3*2) + 4, bn 2*4, dense 16 x (4*4*4) + 16, bn 2*16, dense 2 x 16 + 2.
  EXPECT_EQ(net->num_params(), 4 * 18 + 4 + 8 + 16 * 64 + 16 + 32 + 2 * 16 + 2);
  EXPECT_EQ(net->state().size(), 2u * 4 + 2 * 16);  // running mean and variance per channel
  // Its spec rebuilds it (dense(out) resolved).
  EXPECT_EQ(net->spec().layers, with_output_size(pixel_actor(), 2));
  EXPECT_EQ(make_model(net->spec(), kImage, 2, Activation::kTanh, 1)->num_params(), net->num_params());
}

TEST(ModelTest, LayersThatDoNotMakeWhatTheAlgorithmReadsAreRefusedNamingWhy) {
  EXPECT_THAT(refusal([] { make_model({{}, layers({"dense(5)", "tanh"})}, kImage, 2, Activation::kTanh, 1); }),
              HasSubstr("they make 5 values, this network needs 2 (end in dense(out))"));
  EXPECT_THAT(refusal([] { make_model({{}, layers({"dense(out)"})}, kImage, 2, Activation::kTanh, 1); }),
              HasSubstr("must end in tanh"));
  EXPECT_THAT(refusal([] { make_model({{}, layers({"dense(out)", "relu"})}, kImage, 4, Activation::kIdentity, 1); }),
              HasSubstr("must not end in an activation"));
  EXPECT_THAT(refusal([] { make_model({{}, layers({"dense(8)", "conv2d(2, kernel 3)", "dense(out)"})}, kImage, 2,
                                      Activation::kIdentity, 1); }),
              HasSubstr("layer 1, conv2d(2, kernel 3, stride 1, padding 0): needs an image"));
  EXPECT_THAT(refusal([] { make_critic({{}, layers({"dense(4)"}), {}, {}}, kImage, 2, 1, 1); }),
              HasSubstr("without joint layers"));
  EXPECT_THAT(refusal([] { make_critic({{}, layers({"dense(out)"}), {}, layers({"dense(out)"})}, kImage, 2, 1, 1); }),
              HasSubstr("dense(out) belongs in the joint layers"));
  EXPECT_THAT(refusal([] { make_critic({{}, layers({"pixels"}), {}, layers({"dense(out)", "relu"})}, kImage, 2, 1, 1); }),
              HasSubstr("must not end in an activation"));
}

// Every parameter and every state value is in exactly one named tensor.
void expect_tensors_cover(const Trainable& m) {
  std::vector<int> params(m.params().size(), 0), state(m.state().size(), 0);
  for (const TensorInfo& t : m.tensors()) {
    auto& seen = t.state ? state : params;
    ASSERT_LE(t.offset + t.size(), seen.size()) << t.name;
    for (std::size_t i = 0; i < t.size(); ++i) ++seen[t.offset + i];
  }
  EXPECT_TRUE(std::ranges::all_of(params, [](int n) { return n == 1; })) << m.describe();
  EXPECT_TRUE(std::ranges::all_of(state, [](int n) { return n == 1; })) << m.describe();
}

TEST(ModelTest, TensorsNameEveryParameterAndStatisticOnce) {
  auto net = make_model({{}, pixel_actor()}, kImage, 2, Activation::kTanh, 1);
  std::vector<std::string> names;
  for (const TensorInfo& t : net->tensors()) names.push_back(t.name);
  EXPECT_THAT(names, ::testing::ElementsAre("1.weight", "1.bias", "2.weight", "2.bias", "2.running_mean", "2.running_var",
                                            "5.weight", "5.bias", "6.weight", "6.bias", "6.running_mean", "6.running_var",
                                            "8.weight", "8.bias"));
  EXPECT_EQ(net->tensors()[0].shape, (std::vector<uint32_t>{4, 18}));  // conv: out channels x 3*3*2
  EXPECT_EQ(net->tensors()[6].shape, (std::vector<uint32_t>{16, 64}));
  expect_tensors_cover(*net);
  expect_tensors_cover(*make_model({{7, 3}, {}}, {1, 1, 4}, 2, Activation::kTanh, 1));
  auto critic = make_critic({{}, layers({"pixels", "conv2d(3, kernel 3, stride 2)", "batch_norm", "flatten"}),
                             layers({"batch_norm", "dense(4)"}), layers({"dense(8)", "batch_norm", "relu", "dense(out)"})},
                            kImage, 2, 3, 1);
  expect_tensors_cover(*critic);
  std::vector<std::string> critic_names;
  for (const TensorInfo& t : critic->tensors()) critic_names.push_back(t.name);
  EXPECT_THAT(critic_names, ::testing::Contains("observation.2.running_var"));
  EXPECT_THAT(critic_names, ::testing::Contains("action.0.running_mean"));
  EXPECT_THAT(critic_names, ::testing::Contains("joint.3.weight"));
  expect_tensors_cover(*make_critic({{8}, {}, {}, {}}, {1, 1, 3}, 2, 1, 1));
}

// Parameters drawn, and running statistics moved off their start by training passes.
void train_a_little(Model& m, int batch, uint64_t seed) {
  Rng rng(seed);
  m.init(rng, std::nullopt);
  Eigen::MatrixXf x(m.input_size(), batch);
  for (int k = 0; k < 3; ++k) {
    for (Eigen::Index i = 0; i < x.size(); ++i) x.data()[i] = float(rng.uniform(0, 255));
    m.forward(x, Mode::kTrain);
  }
}

TEST(ModelTest, TensorsCarryTheRunningStatisticsThroughAMessageAndABadOneChangesNothing) {
  auto from = make_model({{}, pixel_actor()}, kImage, 2, Activation::kTanh, 8);
  train_a_little(*from, 8, 1);
  ASSERT_TRUE(std::ranges::any_of(from->state(), [](float v) { return v != 0 && v != 1; }));
  capnp::MallocMessageBuilder message;
  auto list = message.initRoot<proto::PolicyWeights>().initLayers(tensor_count(*from));
  write_tensors(*from, "actor", list);
  auto to = make_model({{}, pixel_actor()}, kImage, 2, Activation::kTanh, 8);
  read_tensors(*to, "actor", list.asReader());
  EXPECT_TRUE(std::ranges::equal(to->params(), from->params()));
  EXPECT_TRUE(std::ranges::equal(to->state(), from->state()));
  // Same values, same actions in eval mode.
  Eigen::MatrixXf x = Eigen::MatrixXf::Constant(from->input_size(), 2, 100.0f);
  const Eigen::MatrixXf a = from->forward(x, Mode::kEval);
  EXPECT_EQ(Eigen::MatrixXf(to->forward(x, Mode::kEval)), a);

  // A running variance that is not finite is refused, naming it; nothing is read.
  for (auto t : list) {
    if (std::string(t.getName().cStr()) == "actor.6.running_var") t.getValues().set(3, std::nanf(""));
  }
  auto fresh = make_model({{}, pixel_actor()}, kImage, 2, Activation::kTanh, 8);
  train_a_little(*fresh, 8, 2);
  const std::vector<float> params(fresh->params().begin(), fresh->params().end());
  const std::vector<float> state(fresh->state().begin(), fresh->state().end());
  try {
    read_tensors(*fresh, "actor", list.asReader());
    ADD_FAILURE() << "a NaN running variance was read";
  } catch (const bus::BadMessage& e) {
    EXPECT_THAT(e.what(), HasSubstr("tensor actor.6.running_var holds a non-finite value at 3"));
  }
  EXPECT_TRUE(std::ranges::equal(fresh->params(), params));
  EXPECT_TRUE(std::ranges::equal(fresh->state(), state));
}

TEST(ModelTest, TargetsAverageParametersAndCopyStatistics) {
  auto online = make_model({{}, pixel_actor()}, kImage, 2, Activation::kTanh, 8);
  auto target = make_model({{}, pixel_actor()}, kImage, 2, Activation::kTanh, 8);
  train_a_little(*online, 8, 3);
  train_a_little(*target, 8, 4);
  const std::vector<float> before(target->params().begin(), target->params().end());
  follow(*target, *online, 0.25f);
  for (std::size_t i = 0; i < before.size(); ++i) {
    EXPECT_NEAR(target->params()[i], 0.25f * online->params()[i] + 0.75f * before[i], 1e-6f) << i;
  }
  EXPECT_TRUE(std::ranges::equal(target->state(), online->state()));
  auto other = make_model({{}, layers({"dense(out)", "tanh"})}, kImage, 2, Activation::kTanh, 8);
  EXPECT_THROW(follow(*other, *online, 0.5f), std::invalid_argument);
}

TEST(ModelTest, SwapExchangesParametersAndStatisticsOfTheSameArchitectureOnly) {
  auto a = make_model({{}, pixel_actor()}, kImage, 2, Activation::kTanh, 8);
  auto b = make_model({{}, pixel_actor()}, kImage, 2, Activation::kTanh, 8);
  train_a_little(*a, 8, 5);
  train_a_little(*b, 8, 6);
  const std::vector<float> pa(a->params().begin(), a->params().end()), sa(a->state().begin(), a->state().end());
  const std::vector<float> pb(b->params().begin(), b->params().end()), sb(b->state().begin(), b->state().end());
  a->swap_params(*b);
  EXPECT_TRUE(std::ranges::equal(a->params(), pb) && std::ranges::equal(a->state(), sb));
  EXPECT_TRUE(std::ranges::equal(b->params(), pa) && std::ranges::equal(b->state(), sa));
  auto mlp = make_model({{16}, {}}, kImage, 2, Activation::kTanh, 8);
  EXPECT_THROW(a->swap_params(*mlp), std::invalid_argument);
  EXPECT_THROW(mlp->swap_params(*a), std::invalid_argument);
}

// The MLP critic is the MLP over [s; a]; its dQ/da is the action rows of dQ/d[s; a].
TEST(CriticModelTest, AnMlpCriticIsTheMlpOverTheConcatenation) {
  auto critic = make_critic({{16, 8}, {}, {}, {}}, {1, 1, 3}, 2, 1, 5);
  Rng rng(7);
  critic->init(rng, std::nullopt);
  Mlp same({5, 16, 8, 1}, Activation::kRelu, Activation::kIdentity, 5);
  std::ranges::copy(critic->params(), same.params().begin());
  Eigen::MatrixXf s = Eigen::MatrixXf::Random(3, 5), a = Eigen::MatrixXf::Random(2, 5), in(5, 5);
  in << s, a;
  EXPECT_EQ(Eigen::MatrixXf(critic->forward(s, a, Mode::kTrain)), Eigen::MatrixXf(same.forward(in)));
  const Eigen::MatrixXf dy = Eigen::MatrixXf::Random(1, 5);
  const Eigen::MatrixXf da = critic->backward_action(dy, ParamGrads::kSkip);
  EXPECT_EQ(da, Eigen::MatrixXf(same.backward_input(dy).bottomRows(2)));
}

// A joined critic is its JoinedNetwork with buffers of its own: the same values give the same
// Q, dQ/da and parameter gradients.
TEST(CriticModelTest, AJoinedCriticIsItsJoinedNetwork) {
  const CriticSpec spec{{}, layers({"pixels", "conv2d(3, kernel 3, stride 2)", "batch_norm", "relu", "flatten"}),
                        layers({"dense(4)", "relu"}), layers({"dense(8)", "layer_norm", "relu", "dense(out)"})};
  auto critic = make_critic(spec, kImage, 2, 1, 6);
  Rng rng(8);
  critic->init(rng, std::nullopt);
  JoinedNetwork same(kImage, spec.observation, 2, spec.action, with_output_size(spec.joint, 1), 6);
  std::vector<float> params(critic->params().begin(), critic->params().end()), grads(params.size());
  std::vector<float> state(critic->state().begin(), critic->state().end());
  const LayerParams<float> p{params, grads, state};
  Eigen::MatrixXf s(kImage.size(), 6), a = Eigen::MatrixXf::Random(2, 6);
  for (Eigen::Index i = 0; i < s.size(); ++i) s.data()[i] = float(rng.uniform(0, 255));
  EXPECT_EQ(Eigen::MatrixXf(critic->forward(s, a, Mode::kTrain)), Eigen::MatrixXf(same.forward(p, s, a, Mode::kTrain)));
  EXPECT_TRUE(std::ranges::equal(critic->state(), state));  // both moved their statistics alike
  const Eigen::MatrixXf dy = Eigen::MatrixXf::Random(1, 6);
  const Eigen::MatrixXf da = critic->backward_action(dy, ParamGrads::kCompute);
  EXPECT_EQ(da, Eigen::MatrixXf(same.backward_input(p, dy, ParamGrads::kCompute)));
  EXPECT_TRUE(std::ranges::equal(critic->grads(), grads));
}

// pixels: x / 255 - 0.5 forward, and its gradient 1/255, against central differences.
TEST(PixelsLayerTest, MapsZeroTo255OntoPlusMinusAHalfWithItsGradient) {
  BasicNetwork<double> net({2, 2, 1}, {parse_layer("pixels")}, 3);
  const std::vector<double> none;
  std::vector<double> no_grads;
  std::vector<double> no_state;
  const LayerParams<double> p{none, no_grads, no_state};
  Eigen::MatrixXd x(4, 3);
  x << 0, 255, 10,  //
      255, 0, 20,     //
      51, 10, 30,     //
      127.5, 20, 35;
  const Eigen::MatrixXd y = net.forward(p, x, Mode::kEval);
  EXPECT_DOUBLE_EQ(y(0, 0), -0.5);
  EXPECT_DOUBLE_EQ(y(0, 1), 0.5);
  for (Eigen::Index i = 0; i < y.size(); ++i) EXPECT_DOUBLE_EQ(y.data()[i], x.data()[i] / 255 - 0.5) << i;
  const Eigen::MatrixXd dy = Eigen::MatrixXd::Random(4, 3);
  const Eigen::MatrixXd dx = net.backward_input(p, dy, ParamGrads::kSkip);
  for (Eigen::Index i = 0; i < dx.size(); ++i) {
    const double h = 1e-3;
    Eigen::MatrixXd xp = x, xm = x;
    xp.data()[i] += h;
    xm.data()[i] -= h;
    const double numeric = (dy.cwiseProduct(Eigen::MatrixXd(net.forward(p, xp, Mode::kEval))).sum() -
                            dy.cwiseProduct(Eigen::MatrixXd(net.forward(p, xm, Mode::kEval))).sum()) / (2 * h);
    EXPECT_NEAR(dx.data()[i], numeric, 1e-9) << i;
  }
}

// A frame stack (frames one after another, as Gymnasium stacks them) is read as one image
// whose channels are the frames' channels: the same network on the interleaved image gives
// the same output, and the gradient comes back in the stack's own layout.
TEST(FrameStackInputTest, FramesBecomeChannelsForwardAndBackward) {
  const ImageShape stack{3, 4, 2, 3}, image{3, 4, 6};
  const std::vector<LayerSpec> chain = layers({"conv2d(2, kernel 2)", "relu", "flatten", "dense(3)"});
  BasicNetwork<double> stacked(stack, chain, 2), interleaved(image, chain, 2);
  ASSERT_EQ(stacked.num_params(), interleaved.num_params());
  std::vector<double> values(std::size_t(stacked.num_params())), grads_a(values.size()), grads_b(values.size()), state;
  Rng rng(11);
  stacked.init_default(values, state, rng);
  Eigen::MatrixXd x = Eigen::MatrixXd::Random(stack.size(), 2), xi(image.size(), 2);
  const int pixels = 12;
  auto at_stack = [&](int f, int p, int c) { return (f * pixels + p) * 2 + c; };
  auto at_image = [&](int f, int p, int c) { return p * 6 + f * 2 + c; };
  for (int j = 0; j < 2; ++j)
    for (int f = 0; f < 3; ++f)
      for (int p = 0; p < pixels; ++p)
        for (int c = 0; c < 2; ++c) xi(at_image(f, p, c), j) = x(at_stack(f, p, c), j);
  const Eigen::MatrixXd y = stacked.forward({values, grads_a, state}, x, Mode::kTrain);
  EXPECT_EQ(y, Eigen::MatrixXd(interleaved.forward({values, grads_b, state}, xi, Mode::kTrain)));
  const Eigen::MatrixXd dy = Eigen::MatrixXd::Random(3, 2);
  const Eigen::MatrixXd dx = stacked.backward_input({values, grads_a, state}, dy, ParamGrads::kCompute);
  const Eigen::MatrixXd dxi = interleaved.backward_input({values, grads_b, state}, dy, ParamGrads::kCompute);
  EXPECT_EQ(grads_a, grads_b);
  for (int j = 0; j < 2; ++j)
    for (int f = 0; f < 3; ++f)
      for (int p = 0; p < pixels; ++p)
        for (int c = 0; c < 2; ++c) EXPECT_EQ(dx(at_stack(f, p, c), j), dxi(at_image(f, p, c), j));
}

TEST(FrameStackInputTest, AStackedImageSpaceIsSeenAsFramesOfImagesAndAStackedVectorAsOneVector) {
  Space stacked_gray;
  stacked_gray.shape = {4, 84, 84};
  stacked_gray.frames = 4;
  EXPECT_EQ(observation_shape(stacked_gray), (ImageShape{84, 84, 1, 4}));
  Space rgb;
  rgb.shape = {96, 96, 3};
  EXPECT_EQ(observation_shape(rgb), (ImageShape{96, 96, 3, 1}));
  Space stacked_vector;
  stacked_vector.shape = {3, 3};
  stacked_vector.frames = 3;
  EXPECT_EQ(observation_shape(stacked_vector), (ImageShape{1, 1, 9, 1}));
}

// deploy/configs/carracing-ddpg-paper.toml holds the CarRacing document's networks (its
// tables 2 and 3) on grey 96 x 96 frames and its 2-dim action. Actor: conv 24 x 24 x 4 ->
// 11 x 11 x 8 -> 4 x 4 x 12, flatten 192, BatchNorm, Dense 400 + BatchNorm + ReLU, Dense 500 +
// BatchNorm + ReLU, Dense 2 + BatchNorm + tanh: 283,026 trainable parameters (the running
// statistics are not). Critic: the same trunk and Dense 400/500 for the image, the action
// through BatchNorm, Dense 64, BatchNorm, ReLU, joined (564) into Dense 256, Dense 256, Dense
// 1: 493,033 (the count the document gives, that of the critic without BatchNorm after the
// two joint Dense 256 layers its table lists).
TEST(ModelTest, TheCarRacingPaperConfigHasTheDocumentsNetworks) {
  const RunConfig c = load_config(std::string(POLYAK_SOURCE_DIR) + "/deploy/configs/carracing-ddpg-paper.toml");
  ASSERT_TRUE(c.wrappers.grayscale && c.wrappers.car_pedal);
  const ImageShape grey{96, 96, 1};
  const auto actor = make_policy_model(policy_head(c), grey, policy_model_spec(c), 2, 64);
  EXPECT_EQ(actor->num_params(), 283026);
  EXPECT_EQ(actor->state().size(), 2u * (192 + 400 + 500 + 2));
  const CriticSpec spec{{}, parse_layers(c.learner.critic_observation_layers), parse_layers(c.learner.critic_action_layers),
                        parse_layers(c.learner.critic_layers)};
  const auto critic = make_critic(spec, grey, 2, 1, 64);
  EXPECT_EQ(critic->num_params(), 493033);
  EXPECT_EQ(critic->output_size(), 1);
}

}  // namespace
}  // namespace polyak::nn
