// Parameters <-> Cap'n Proto tensors (PolicyWeights messages and checkpoints).
//
// A network is written as one tensor per weight matrix and bias vector, named
// "<prefix>.<layer>.weight" (shape [out, in], column-major values) and
// "<prefix>.<layer>.bias" (shape [out]). Reading checks names, shapes and finiteness
// before touching the network: a bad message leaves the network unchanged.
#pragma once

#include <capnp/list.h>

#include <span>
#include <string>

#include "common/nn/mlp.h"
#include "polyak/proto/weights.capnp.h"

namespace polyak::nn {

// Number of tensors write_tensors produces for `net`.
inline unsigned tensor_count(const Mlp& net) { return 2u * unsigned(net.num_layers()); }

// Writes the tensors of `net` into list[first .. first + tensor_count(net)).
void write_tensors(const Mlp& net, const std::string& prefix,
                   capnp::List<proto::Tensor>::Builder list, unsigned first = 0);

// Writes a flat vector (e.g. optimiser moments) as one tensor of shape [n].
void write_vector(std::span<const float> values, const std::string& name, proto::Tensor::Builder out);

// Reads the tensors written by write_tensors (found by name anywhere in `list`) into `net`.
// Throws bus::BadMessage naming the first problem (missing tensor, shape, NaN/Inf).
void read_tensors(Mlp& net, const std::string& prefix, capnp::List<proto::Tensor>::Reader list);

// Reads a tensor written by write_vector into `out` (sizes must match).
void read_vector(std::span<float> out, const std::string& name, capnp::List<proto::Tensor>::Reader list);

}  // namespace polyak::nn
