#include "common/nn/model.h"

#include <algorithm>
#include <stdexcept>
#include <string>
#include <utility>

#include "common/nn/aligned_buffer.h"
#include "common/nn/mlp.h"
#include "common/nn/polyak.h"

namespace polyak::nn {
namespace {

std::string describe_layers(const std::vector<LayerSpec>& layers) {
  std::string text;
  for (const LayerSpec& s : layers) text += (text.empty() ? "" : ", ") + describe(s);
  return "[" + text + "]";
}

// A chain of layers (common/nn/network.h) with its own buffers.
class NetworkModel final : public OwnedBuffers<Model> {
 public:
  NetworkModel(ImageShape input, const std::vector<LayerSpec>& layers, int max_batch)
      : NetworkModel(Network(input, layers, max_batch), max_batch) {}
  NetworkModel(const NetworkModel&) = default;

  std::unique_ptr<Model> clone() const override { return std::make_unique<NetworkModel>(*this); }
  int input_size() const override { return net_.input_size(); }
  int output_size() const override { return net_.output_size(); }
  int max_batch() const override { return max_batch_; }
  std::vector<TensorInfo> tensors() const override { return net_.tensors(); }
  std::string describe() const override { return describe_layers(net_.layers()); }
  ModelSpec spec() const override { return {{}, net_.layers()}; }
  void init(Rng& rng, std::optional<double> final_layer_bound) override {
    net_.init_default(params_.span(), state_.span(), rng, final_layer_bound);
  }
  ConstView forward(Eigen::Ref<const Matrix> x, Mode mode) override { return net_.forward(view(), x, mode); }
  void backward(Eigen::Ref<const Matrix> dy) override { net_.backward(view(), dy); }
  ConstView backward_input(Eigen::Ref<const Matrix> dy, ParamGrads param_grads) override {
    return net_.backward_input(view(), dy, param_grads);
  }
  void swap_params(Model& other) override {
    auto* o = dynamic_cast<NetworkModel*>(&other);
    if (o == nullptr || o->net_.layers() != net_.layers() || o->net_.input_shape() != net_.input_shape()) {
      throw std::invalid_argument("swap_params: " + other.describe() + " is not " + describe());
    }
    std::swap(params_, o->params_);
    std::swap(state_, o->state_);
  }

 private:
  NetworkModel(Network net, int max_batch)
      : OwnedBuffers(net.num_params(), net.num_state()), net_(std::move(net)), max_batch_(max_batch) {}

  Network net_;
  int max_batch_;
};

void check_same(const Trainable& a, const Trainable& b, const char* what) {
  if (a.params().size() != b.params().size() || a.state().size() != b.state().size()) {
    throw std::invalid_argument(std::string(what) + ": " + a.describe() + " and " + b.describe() + " differ");
  }
}

}  // namespace

void follow(Trainable& target, const Trainable& online, float tau) {
  check_same(target, online, "follow");
  polyak_average(target.params(), online.params(), tau);
  std::ranges::copy(online.state(), target.state().begin());
}

void copy_into(Trainable& to, const Trainable& from) {
  check_same(to, from, "copy_into");
  std::ranges::copy(from.params(), to.params().begin());
  std::ranges::copy(from.state(), to.state().begin());
}

std::unique_ptr<Model> make_model(const ModelSpec& spec, ImageShape input, int outputs, Activation output,
                                  int max_batch) {
  if (spec.layers.empty()) {
    std::vector<int> sizes{input.size()};
    sizes.insert(sizes.end(), spec.hidden.begin(), spec.hidden.end());
    sizes.push_back(outputs);
    return std::make_unique<Mlp>(sizes, Activation::kRelu, output, max_batch);
  }
  const auto layers = with_output_size(spec.layers, outputs);
  auto model = std::make_unique<NetworkModel>(input, layers, max_batch);
  const LayerSpec::Kind last = layers.back().kind;
  auto refuse = [&](const std::string& why) {
    throw std::invalid_argument("layers " + describe_layers(spec.layers) + ": " + why);
  };
  if (model->output_size() != outputs) {
    refuse("they make " + std::to_string(model->output_size()) + " values, this network needs " + std::to_string(outputs) +
           " (end in dense(out))");
  }
  if (output == Activation::kTanh && last != LayerSpec::Kind::kTanh) refuse("this network must end in tanh");
  if (output == Activation::kRelu && last != LayerSpec::Kind::kRelu) refuse("this network must end in relu");
  if (output == Activation::kIdentity && (last == LayerSpec::Kind::kTanh || last == LayerSpec::Kind::kRelu)) {
    refuse("this network's output is read raw: it must not end in an activation");
  }
  return model;
}

std::unique_ptr<Model> make_chain(ImageShape input, const std::vector<LayerSpec>& layers, int max_batch) {
  return std::make_unique<NetworkModel>(input, layers, max_batch);
}

}  // namespace polyak::nn
