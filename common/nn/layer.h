// What the layers of a network (common/nn/network.h) share: the views of their part of the
// network's flat buffers, and the mode a forward pass runs in.
//
// A layer owns its structure and its workspace; its parameters, their gradients and its
// state (statistics it keeps but does not train: BatchNorm's running mean and variance) live
// in three flat buffers of the network that holds it, at the layer's offsets, so that Adam,
// Polyak averaging, checkpoints and the weights published to actors see one span each.
#pragma once

#include <cstddef>
#include <span>
#include <stdexcept>
#include <string>
#include <vector>

#include "common/nn/mlp.h"

namespace polyak::nn {

// kTrain: a learner's update (BatchNorm normalises by the batch and moves its running
// statistics); kEval: actors, evaluation and target networks (the running statistics).
enum class Mode { kTrain, kEval };

template <typename Scalar>
struct LayerParams {
  std::span<const Scalar> values;  // the layer's parameters
  std::span<Scalar> grads;         // their gradients, written by a backward pass with ParamGrads::kCompute
  std::span<Scalar> state;         // its untrained statistics, moved by a forward pass in Mode::kTrain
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
