// Parameters and state <-> Cap'n Proto tensors (PolicyWeights messages and checkpoints).
//
// A model is written as one tensor per block its tensors() names (common/nn/model.h), as
// "<prefix>.<name>": for an MLP "<prefix>.<layer>.weight" (shape [out, in], column-major
// values) and "<prefix>.<layer>.bias" (shape [out]); a chain of layers adds its norms' and
// convolutions' blocks and BatchNorm's running statistics. Reading checks names, shapes and
// finiteness before touching the model: a bad message leaves it unchanged.
#pragma once

#include <capnp/list.h>

#include <span>
#include <string>

#include "common/nn/model.h"
#include "polyak/proto/weights.capnp.h"

namespace polyak::nn {

// Number of tensors write_tensors produces for `net`.
inline unsigned tensor_count(const Trainable& net) { return unsigned(net.tensors().size()); }

// Writes the tensors of `net` into list[first .. first + tensor_count(net)).
void write_tensors(const Trainable& net, const std::string& prefix,
                   capnp::List<proto::Tensor>::Builder list, unsigned first = 0);

// Writes a flat vector (e.g. optimiser moments) as one tensor of shape [n].
void write_vector(std::span<const float> values, const std::string& name, proto::Tensor::Builder out);

// Reads the tensors written by write_tensors (found by name anywhere in `list`) into `net`.
// Throws bus::BadMessage naming the first problem (missing tensor, shape, NaN/Inf).
void read_tensors(Trainable& net, const std::string& prefix, capnp::List<proto::Tensor>::Reader list);

// Reads a tensor written by write_vector into `out` (sizes must match).
void read_vector(std::span<float> out, const std::string& name, capnp::List<proto::Tensor>::Reader list);

}  // namespace polyak::nn
