// What the layers of a network (common/nn/network.h) share: the views of their part of the
// network's flat buffers, and the mode a forward pass runs in.
//
// A layer owns its structure and its workspace; its parameters, their gradients and its
// state (statistics it keeps but does not train: BatchNorm's running mean and variance) live
// in three flat buffers of the network that holds it, at the layer's offsets, so that Adam,
// Polyak averaging, checkpoints and the weights published to actors see one span each.
#pragma once

#include <cstddef>
#include <cstdint>
#include <span>
#include <stdexcept>
#include <string>
#include <vector>

namespace polyak::nn {

// The activation of an MLP's layers (common/nn/mlp.h) and of a model's output.
enum class Activation { kIdentity, kRelu, kTanh };

// Whether a backward pass also computes the parameter gradients. TD3's and DDPG's actor
// update needs dQ/da through the critic but not the critic's own gradients: kSkip saves the
// weight-gradient GEMMs, about half of the backward pass.
enum class ParamGrads { kCompute, kSkip };

// kTrain: a learner's update (BatchNorm normalises by the batch and moves its running
// statistics); kEval: actors, evaluation and target networks (the running statistics).
enum class Mode { kTrain, kEval };

template <typename Scalar>
struct LayerParams {
  std::span<const Scalar> values;  // the layer's parameters
  std::span<Scalar> grads;         // their gradients, written by a backward pass with ParamGrads::kCompute
  std::span<Scalar> state;         // its untrained statistics, moved by a forward pass in Mode::kTrain
};

// One named block of a network's parameters or state, as checkpoints and the weights
// protocol write it (common/nn/tensor_io.h): "<layer>.weight", "<layer>.bias",
// "<layer>.running_mean", "<layer>.running_var", with the layer's index in its chain.
// Values are column-major (first index fastest).
struct TensorInfo {
  std::string name;
  std::vector<uint32_t> shape;
  bool state = false;       // in the state buffer, not the parameters
  std::size_t offset = 0;   // into that buffer
  std::size_t size() const {
    std::size_t n = 1;
    for (uint32_t d : shape) n *= d;
    return n;
  }
};

// Throw std::invalid_argument unless a layer's views have its sizes.
inline void check_sizes(const char* layer, std::size_t values, std::size_t expected_values, std::size_t state,
                        std::size_t expected_state) {
  if (values != expected_values || state != expected_state) {
    throw std::invalid_argument(std::string(layer) + ": given " + std::to_string(values) + " parameters and " +
                                std::to_string(state) + " state values, it has " + std::to_string(expected_values) +
                                " and " + std::to_string(expected_state));
  }
}
inline void check_grads(const char* layer, std::size_t grads, std::size_t expected) {
  if (grads != expected) {
    throw std::invalid_argument(std::string(layer) + ": given " + std::to_string(grads) + " gradients for " +
                                std::to_string(expected) + " parameters");
  }
}

// Owns parameter, gradient and state buffers for one layer used on its own (tests, benchmarks).
template <typename Scalar>
struct OwnedLayerParams {
  OwnedLayerParams(int params, int state) : values(std::size_t(params)), grads(std::size_t(params)), state(std::size_t(state)) {}
  LayerParams<Scalar> view() { return {values, grads, state}; }
  std::vector<Scalar> values, grads, state;
};

}  // namespace polyak::nn
