// The trained actor as an ONNX model that maps a raw environment observation to the
// environment action exactly as NetworkPolicy::act does, for serving outside Polyak.
//
// What the model computes, for observations (N x obs_dim, float32, N a dynamic "batch"):
//   every affine layer      Gemm(x, W (out x in), b, transB = 1), then the network's
//                           activation (Relu/Tanh for hidden layers, Tanh for the output);
//   the clamp to [-1, 1]    Clip, as scale_action clamps before scaling;
//   the action scaling      low + (a + 1) * 0.5 * (high - low), in float64 and in this order
//                           as scale_action computes it, then cast back to float32.
// A chain of layers (common/nn/network.h) is exported layer by layer: the observation
// reshaped from (frames, height, width, channels) to an NCHW image of frames x channels
// channels (frame-major, as the network stacks them), pixels as Div 255 and Sub 0.5, conv2d
// as Conv (its weight reordered to (out, channel, ky, kx)), batch_norm as
// BatchNormalization with the running statistics (inference, as actors run it), layer_norm
// as its ReduceMean, Sub, Mul, Sqrt, Div arithmetic (opset 13 has no LayerNormalization),
// flatten and dense after a Transpose back to Polyak's channels-last order, dense as Gemm.
// A SAC policy (head kTanhGaussian, common/policy_head.h) is exported as its deterministic
// action tanh(mean): an MLP with only the mean rows of its last layer, Tanh output; a chain
// with a Slice of its first action_dim outputs, then Tanh.
// Nothing else: NetworkPolicy feeds the raw observation to the network (no observation
// normalisation exists in Polyak), and exploration noise is not part of the policy.
// Output: "action" (N x action_dim, float32). ONNX IR version 7, opset 13.
#pragma once

#include <string>

#include "common/network_policy.h"

namespace polyak::learner {

// The serialised ONNX ModelProto of `policy`.
std::string onnx_model(const NetworkPolicy& policy);

// Writes onnx_model(policy) to `path`. Throws std::runtime_error naming the path if it
// cannot be written.
void export_onnx(const NetworkPolicy& policy, const std::string& path);

}  // namespace polyak::learner
