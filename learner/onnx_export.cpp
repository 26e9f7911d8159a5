#include "learner/onnx_export.h"

#include <Eigen/Core>

#include <bit>
#include <cerrno>
#include <cstdint>
#include <cstring>
#include <fstream>
#include <stdexcept>
#include <string_view>
#include <type_traits>
#include <vector>

#include "common/protobuf_writer.h"

namespace polyak::learner {
namespace {

// The protobuf wire format by common/protobuf_writer.h: the model needs only varints and
// length-delimited fields, whereas Debian's generated ONNX classes (libonnx-dev) would make
// every polyak binary depend on libonnx_proto and libprotobuf for this one subcommand.
// Field numbers are those of onnx/onnx.proto (ONNX 1.12); the test
// (tests/learner/check_onnx.py) parses the result with the onnx package's own protobuf
// classes and runs onnx.checker on it. Repeated scalars are written unpacked, as proto2
// (which onnx.proto is) does by default. A Message is encoded apart and nested whole
// (bytes of its own), so the model is built bottom-up as onnx.proto reads.
class Message {
 public:
  Message& varint(uint32_t field, uint64_t value) {
    protobuf::Writer(out_).varint(field, value);
    return *this;
  }
  Message& bytes(uint32_t field, std::string_view value) {
    protobuf::Writer(out_).bytes(field, value);
    return *this;
  }
  Message& message(uint32_t field, const Message& m) { return bytes(field, m.out_); }
  const std::string& str() const { return out_; }

 private:
  std::string out_;
};

// TensorProto.DataType.
constexpr int kFloat = 1;
constexpr int kDouble = 11;
// AttributeProto.AttributeType.
constexpr int kAttributeInt = 2;

// ONNX raw_data is little-endian; so is every machine Polyak runs on.
static_assert(std::endian::native == std::endian::little);

// A TensorProto initializer; values are written as they lie in memory (row-major for the
// shape `dims`).
template <typename T>
Message tensor(const std::string& name, const std::vector<int64_t>& dims, const T* values, size_t n) {
  Message t;
  for (int64_t d : dims) t.varint(1, uint64_t(d));  // dims
  t.varint(2, std::is_same_v<T, double> ? kDouble : kFloat);  // data_type
  t.bytes(8, name);  // name
  t.bytes(9, std::string_view(reinterpret_cast<const char*>(values), n * sizeof(T)));  // raw_data
  return t;
}

Message int_attribute(const std::string& name, int64_t value) {
  Message a;
  a.bytes(1, name);  // name
  a.varint(3, uint64_t(value));  // i
  a.varint(20, kAttributeInt);  // type
  return a;
}

Message node(const std::string& op, const std::vector<std::string>& inputs, const std::string& output,
             const std::vector<Message>& attributes = {}) {
  Message n;
  for (const auto& i : inputs) n.bytes(1, i);  // input
  n.bytes(2, output);  // output
  n.bytes(3, output);  // name: the value it makes, unique in the graph
  n.bytes(4, op);  // op_type
  for (const auto& a : attributes) n.message(5, a);  // attribute
  return n;
}

// A float32 (batch x features) ValueInfoProto, batch a named dynamic dimension.
Message batch_value(const std::string& name, int features) {
  Message batch, width, shape, tensor_type, type, value;
  batch.bytes(2, "batch");  // Dimension.dim_param
  width.varint(1, uint64_t(features));  // Dimension.dim_value
  shape.message(1, batch).message(1, width);  // TensorShapeProto.dim
  tensor_type.varint(1, kFloat).message(2, shape);  // TypeProto.Tensor: elem_type, shape
  type.message(1, tensor_type);  // TypeProto.tensor_type
  value.bytes(1, name).message(2, type);  // ValueInfoProto: name, type
  return value;
}

// The ONNX operator of an activation ("" for the identity, which needs none).
std::string activation_op(nn::Activation a) {
  switch (a) {
    case nn::Activation::kIdentity: return "";
    case nn::Activation::kRelu: return "Relu";
    case nn::Activation::kTanh: return "Tanh";
  }
  throw std::logic_error("unknown activation");
}

}  // namespace

std::string onnx_model(const NetworkPolicy& policy) {
  // The deterministic action's network: for SAC the mean rows of the last layer through
  // tanh, i.e. what NetworkPolicy::act computes.
  if (policy.head().kind == PolicyHead::Kind::kBranchingQ) {
    throw std::invalid_argument("this is a dqn policy (Q values of " + std::to_string(policy.head().bins) +
                                " bins per action dimension, acted on by an argmax per dimension); the ONNX export "
                                "writes tanh policies only (td3, ddpg, d4pg, sac): evaluate it with `polyak eval`");
  }
  const auto* mlp = dynamic_cast<const nn::Mlp*>(&policy.network());
  if (mlp == nullptr) {
    throw std::invalid_argument("this policy is a network of layers (" + policy.network().describe() +
                                "); the ONNX export writes MLP policies only so far: evaluate it with `polyak eval`");
  }
  const nn::Mlp net = deterministic_network(policy.head(), *mlp, policy.action_space().size());
  const Space& box = policy.action_space();
  std::vector<Message> nodes, initializers;

  std::string x = "observation";
  for (int l = 0; l < net.num_layers(); ++l) {
    const std::string p = "actor." + std::to_string(l);
    // W is (out x in) column-major in Polyak; the initializer holds it row-major (out x in),
    // the shape Polyak documents, and Gemm takes it transposed: y = x W^T + b.
    const Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> w = net.weight(l);
    const Eigen::VectorXf b = net.bias(l);
    initializers.push_back(tensor(p + ".weight", {w.rows(), w.cols()}, w.data(), size_t(w.size())));
    initializers.push_back(tensor(p + ".bias", {b.size()}, b.data(), size_t(b.size())));
    nodes.push_back(node("Gemm", {x, p + ".weight", p + ".bias"}, p + ".affine", {int_attribute("transB", 1)}));
    x = p + ".affine";
    const std::string op = activation_op(l + 1 < net.num_layers() ? net.hidden_activation() : net.output_activation());
    if (!op.empty()) {
      nodes.push_back(node(op, {x}, p + "." + op));
      x = p + "." + op;
    }
  }

  // scale_action: float(lo + (double(clamp(a, -1, 1)) + 1.0) * 0.5 * (hi - lo)). The same
  // operations in the same order and precision, so the model's action is the C++ one
  // rounded identically (the network's own float sums may differ in the last bits).
  const float minus_one = -1.0f, one = 1.0f;
  const double one_d = 1.0, half = 0.5;
  std::vector<double> low, range;
  for (int i = 0; i < box.size(); ++i) {
    low.push_back(double(box.low[size_t(i)]));
    range.push_back(double(box.high[size_t(i)]) - double(box.low[size_t(i)]));
  }
  const auto n = int64_t(box.size());
  initializers.push_back(tensor("clip.min", {}, &minus_one, 1));
  initializers.push_back(tensor("clip.max", {}, &one, 1));
  initializers.push_back(tensor("scale.one", {}, &one_d, 1));
  initializers.push_back(tensor("scale.half", {}, &half, 1));
  initializers.push_back(tensor("action_space.low", {n}, low.data(), low.size()));
  initializers.push_back(tensor("action_space.range", {n}, range.data(), range.size()));
  nodes.push_back(node("Clip", {x, "clip.min", "clip.max"}, "normalised_action"));
  nodes.push_back(node("Cast", {"normalised_action"}, "scale.a", {int_attribute("to", kDouble)}));
  nodes.push_back(node("Add", {"scale.a", "scale.one"}, "scale.a_plus_one"));
  nodes.push_back(node("Mul", {"scale.a_plus_one", "scale.half"}, "scale.fraction"));
  nodes.push_back(node("Mul", {"scale.fraction", "action_space.range"}, "scale.offset"));
  nodes.push_back(node("Add", {"action_space.low", "scale.offset"}, "scale.action"));
  nodes.push_back(node("Cast", {"scale.action"}, "action", {int_attribute("to", kFloat)}));

  Message graph;
  for (const auto& m : nodes) graph.message(1, m);  // node
  graph.bytes(2, "polyak_actor");  // name
  for (const auto& m : initializers) graph.message(5, m);  // initializer
  graph.bytes(10, "observation (batch x obs_dim) -> action (batch x action_dim) in environment units");  // doc_string
  graph.message(11, batch_value("observation", net.input_size()));  // input
  graph.message(12, batch_value("action", net.output_size()));  // output

  Message opset;
  opset.bytes(1, "").varint(2, 13);  // OperatorSetIdProto: the default domain, version 13
  Message model;
  model.varint(1, 7);  // ir_version: 7 goes with opset 13
  model.bytes(2, "polyak");  // producer_name
  model.message(7, graph);  // graph
  model.message(8, opset);  // opset_import
  return model.str();
}

void export_onnx(const NetworkPolicy& policy, const std::string& path) {
  const std::string bytes = onnx_model(policy);
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  if (!out) throw std::runtime_error("cannot write " + path + ": " + std::strerror(errno));
  out.write(bytes.data(), std::streamsize(bytes.size()));
  out.close();
  if (!out) throw std::runtime_error("cannot write " + path + ": " + std::strerror(errno));
}

}  // namespace polyak::learner
