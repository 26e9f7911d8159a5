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
  Message& float32(uint32_t field, float value) {
    protobuf::Writer(out_).float32(field, value);
    return *this;
  }
  const std::string& str() const { return out_; }

 private:
  std::string out_;
};

// TensorProto.DataType.
constexpr int kFloat = 1;
constexpr int kInt64 = 7;
constexpr int kDouble = 11;
// AttributeProto.AttributeType.
constexpr int kAttributeFloat = 1;
constexpr int kAttributeInt = 2;
constexpr int kAttributeInts = 7;

// ONNX raw_data is little-endian; so is every machine Polyak runs on.
static_assert(std::endian::native == std::endian::little);

// A TensorProto initializer; values are written as they lie in memory (row-major for the
// shape `dims`).
template <typename T>
Message tensor(const std::string& name, const std::vector<int64_t>& dims, const T* values, size_t n) {
  Message t;
  for (int64_t d : dims) t.varint(1, uint64_t(d));  // dims
  t.varint(2, std::is_same_v<T, double> ? kDouble : std::is_same_v<T, int64_t> ? kInt64 : kFloat);  // data_type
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

Message ints_attribute(const std::string& name, const std::vector<int64_t>& values) {
  Message a;
  a.bytes(1, name);  // name
  for (int64_t v : values) a.varint(8, uint64_t(v));  // ints
  a.varint(20, kAttributeInts);  // type
  return a;
}

Message float_attribute(const std::string& name, float value) {
  Message a;
  a.bytes(1, name);  // name
  a.float32(2, value);  // f
  a.varint(20, kAttributeFloat);  // type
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

// The graph being built: its nodes and initializers, each value named once.
struct Graph {
  std::vector<Message> nodes, initializers;
  // Adds node `op` making `output` and returns its name.
  std::string op(const std::string& type, const std::vector<std::string>& inputs, const std::string& output,
                 const std::vector<Message>& attributes = {}) {
    nodes.push_back(node(type, inputs, output, attributes));
    return output;
  }
  template <typename T>
  std::string constant(const std::string& name, const std::vector<int64_t>& dims, const std::vector<T>& values) {
    initializers.push_back(tensor(name, dims, values.data(), values.size()));
    return name;
  }
};

// An MLP's affine layers and activations from `x`; returns its output's name.
std::string write_mlp(Graph& g, const nn::Mlp& net, std::string x) {
  for (int l = 0; l < net.num_layers(); ++l) {
    const std::string p = "actor." + std::to_string(l);
    // W is (out x in) column-major in Polyak; the initializer holds it row-major (out x in),
    // the shape Polyak documents, and Gemm takes it transposed: y = x W^T + b.
    const Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> w = net.weight(l);
    const Eigen::VectorXf b = net.bias(l);
    g.initializers.push_back(tensor(p + ".weight", {w.rows(), w.cols()}, w.data(), size_t(w.size())));
    g.initializers.push_back(tensor(p + ".bias", {b.size()}, b.data(), size_t(b.size())));
    x = g.op("Gemm", {x, p + ".weight", p + ".bias"}, p + ".affine", {int_attribute("transB", 1)});
    const std::string op = activation_op(l + 1 < net.num_layers() ? net.hidden_activation() : net.output_activation());
    if (!op.empty()) x = g.op(op, {x}, p + "." + op);
  }
  return x;
}

// A chain of layers (common/nn/network.h) in ONNX. Between convolutions the values are
// NCHW images, as ONNX's Conv and BatchNormalization read them; Polyak's order (height,
// width, channels, channel fastest) is restored before whatever reads features in order
// (flatten, dense, layer_norm).
class ChainWriter {
 public:
  ChainWriter(Graph& g, const nn::Model& net) : g_(g), net_(net), tensors_(net.tensors()) {}

  // The observation (batch x obs_dim) as the network reads `input`, through every layer;
  // returns the output's name (batch x outputs).
  std::string write(nn::ImageShape input, std::string x) {
    shape_ = {input.height, input.width, input.channels * input.frames};
    if (input.height * input.width > 1) {
      // (frames, H, W, C) row-major -> NCHW with channel f * C + c, as the network stacks frames.
      x = reshape(x, {-1, input.frames, input.height, input.width, input.channels}, "input.frames");
      x = g_.op("Transpose", {x}, "input.nchw5", {ints_attribute("perm", {0, 1, 4, 2, 3})});
      x = reshape(x, {-1, shape_.c, shape_.h, shape_.w}, "input.nchw");
      image_ = true;
    }
    const auto layers = net_.spec().layers;
    for (size_t l = 0; l < layers.size(); ++l) x = layer(int(l), layers[l], x);
    return flat(x, "output");
  }

 private:
  struct Shape {
    int h = 1, w = 1, c = 1;
  };

  std::string layer(int l, const nn::LayerSpec& spec, std::string x) {
    using K = nn::LayerSpec::Kind;
    const std::string p = "actor." + std::to_string(l);
    switch (spec.kind) {
      case K::kPixels:  // x / 255 - 0.5, in float32 as common/nn/network.cpp computes it
        x = g_.op("Div", {x, g_.constant<float>(p + ".scale", {}, {255.0f})}, p + ".scaled");
        return g_.op("Sub", {x, g_.constant<float>(p + ".offset", {}, {0.5f})}, p + ".pixels");
      case K::kRelu: return g_.op("Relu", {x}, p + ".Relu");
      case K::kTanh: return g_.op("Tanh", {x}, p + ".Tanh");
      case K::kFlatten: return flat(x, p);
      case K::kConv2d: return conv(l, spec, x);
      case K::kDense: return dense(l, x);
      case K::kBatchNorm: {
        const auto values = [&](const char* name) { return param(l, name); };
        return g_.op("BatchNormalization",
                     {x, g_.constant(p + ".weight", {int64_t(values("weight").size())}, values("weight")),
                      g_.constant(p + ".bias", {int64_t(values("bias").size())}, values("bias")),
                      g_.constant(p + ".running_mean", {int64_t(values("running_mean").size())}, values("running_mean")),
                      g_.constant(p + ".running_var", {int64_t(values("running_var").size())}, values("running_var"))},
                     p + ".BatchNormalization", {float_attribute("epsilon", float(spec.epsilon))});
      }
      case K::kLayerNorm: return layer_norm(l, spec, x);
    }
    throw std::logic_error("unknown layer kind");
  }

  // A tensor's values, row-major as its shape reads (a weight (out x in) from column-major).
  std::vector<float> param(int l, const std::string& name) const {
    const std::string full = std::to_string(l) + "." + name;
    for (const auto& t : tensors_) {
      if (t.name != full) continue;
      const auto all = t.state ? net_.state() : net_.params();
      const auto block = all.subspan(t.offset, t.size());
      if (t.shape.size() != 2) return {block.begin(), block.end()};
      const size_t rows = t.shape[0], cols = t.shape[1];
      std::vector<float> out(block.size());
      for (size_t r = 0; r < rows; ++r) {
        for (size_t c = 0; c < cols; ++c) out[r * cols + c] = block[r + c * rows];
      }
      return out;
    }
    throw std::logic_error("onnx export: the network has no tensor " + full);
  }

  std::string conv(int l, const nn::LayerSpec& spec, const std::string& x) {
    const std::string p = "actor." + std::to_string(l);
    const int o = spec.size, k = spec.kernel, c = shape_.c;
    // Polyak's row o: (ky, kx, channel), channel fastest; ONNX's W: (o, channel, ky, kx).
    const std::vector<float> w = param(l, "weight");
    std::vector<float> onnx_w(w.size());
    for (int oc = 0; oc < o; ++oc) {
      for (int ky = 0; ky < k; ++ky) {
        for (int kx = 0; kx < k; ++kx) {
          for (int ch = 0; ch < c; ++ch) {
            onnx_w[size_t(((oc * c + ch) * k + ky) * k + kx)] = w[size_t(oc) * size_t(k * k * c) + size_t((ky * k + kx) * c + ch)];
          }
        }
      }
    }
    const int pad = spec.padding, stride = spec.stride;
    const std::string y = g_.op("Conv",
                                {x, g_.constant(p + ".weight", {o, c, k, k}, onnx_w), g_.constant(p + ".bias", {o}, param(l, "bias"))},
                                p + ".Conv",
                                {ints_attribute("kernel_shape", {k, k}), ints_attribute("pads", {pad, pad, pad, pad}),
                                 ints_attribute("strides", {stride, stride})});
    shape_ = {(shape_.h + 2 * pad - k) / stride + 1, (shape_.w + 2 * pad - k) / stride + 1, o};
    return y;
  }

  std::string dense(int l, const std::string& x) {
    const std::string p = "actor." + std::to_string(l);
    const std::vector<float> w = param(l, "weight"), b = param(l, "bias");
    const auto out = int64_t(b.size());
    const std::string in = flat(x, p + ".in");
    shape_ = {1, 1, int(out)};
    return g_.op("Gemm", {in, g_.constant(p + ".weight", {out, int64_t(w.size()) / out}, w), g_.constant(p + ".bias", {out}, b)},
                 p + ".Gemm", {int_attribute("transB", 1)});
  }

  // y = gamma (x - mean) / sqrt(var + epsilon) + beta over each sample's features (opset 13
  // has no LayerNormalization): ReduceMean, Sub, Mul, ReduceMean, Add, Sqrt, Div, Mul, Add.
  std::string layer_norm(int l, const nn::LayerSpec& spec, const std::string& x) {
    const std::string p = "actor." + std::to_string(l);
    const Shape keep = shape_;
    const bool image = image_;
    const std::string in = flat(x, p + ".in");
    const auto n = int64_t(keep.h) * keep.w * keep.c;
    const auto mean = g_.op("ReduceMean", {in}, p + ".mean", {ints_attribute("axes", {1})});
    const auto centred = g_.op("Sub", {in, mean}, p + ".centred");
    const auto square = g_.op("Mul", {centred, centred}, p + ".square");
    const auto var = g_.op("ReduceMean", {square}, p + ".var", {ints_attribute("axes", {1})});
    const auto eps = g_.op("Add", {var, g_.constant<float>(p + ".epsilon", {}, {float(spec.epsilon)})}, p + ".var_eps");
    const auto sd = g_.op("Sqrt", {eps}, p + ".std");
    const auto normed = g_.op("Div", {centred, sd}, p + ".normed");
    const auto scaled = g_.op("Mul", {normed, g_.constant(p + ".weight", {n}, param(l, "weight"))}, p + ".scaled");
    std::string y = g_.op("Add", {scaled, g_.constant(p + ".bias", {n}, param(l, "bias"))}, p + ".LayerNorm");
    if (image) {  // back to NCHW for the layers after it
      y = reshape(y, {-1, keep.h, keep.w, keep.c}, p + ".nhwc");
      y = g_.op("Transpose", {y}, p + ".nchw", {ints_attribute("perm", {0, 3, 1, 2})});
      shape_ = keep;
      image_ = true;
    }
    return y;
  }

  // The value as (batch x features) in Polyak's order: an NCHW image transposed to NHWC first.
  std::string flat(const std::string& x, const std::string& name) {
    if (!image_) return x;
    image_ = false;
    const std::string nhwc = g_.op("Transpose", {x}, name + ".nhwc", {ints_attribute("perm", {0, 2, 3, 1})});
    return g_.op("Flatten", {nhwc}, name + ".flat", {int_attribute("axis", 1)});
  }

  std::string reshape(const std::string& x, const std::vector<int64_t>& dims, const std::string& name) {
    return g_.op("Reshape", {x, g_.constant(name + ".shape", {int64_t(dims.size())}, dims)}, name);
  }

  Graph& g_;
  const nn::Model& net_;
  std::vector<nn::TensorInfo> tensors_;
  Shape shape_;
  bool image_ = false;  // the current value is an NCHW image
};

// scale_action: float(lo + (double(clamp(a, -1, 1)) + 1.0) * 0.5 * (hi - lo)). The same
// operations in the same order and precision, so the model's action is the C++ one
// rounded identically (the network's own float sums may differ in the last bits).
void write_action_scaling(Graph& g, const std::string& x, const Space& box) {
  std::vector<double> low, range;
  for (int i = 0; i < box.size(); ++i) {
    low.push_back(double(box.low[size_t(i)]));
    range.push_back(double(box.high[size_t(i)]) - double(box.low[size_t(i)]));
  }
  const auto n = int64_t(box.size());
  g.constant<float>("clip.min", {}, {-1.0f});
  g.constant<float>("clip.max", {}, {1.0f});
  g.constant<double>("scale.one", {}, {1.0});
  g.constant<double>("scale.half", {}, {0.5});
  g.constant("action_space.low", {n}, low);
  g.constant("action_space.range", {n}, range);
  g.op("Clip", {x, "clip.min", "clip.max"}, "normalised_action");
  g.op("Cast", {"normalised_action"}, "scale.a", {int_attribute("to", kDouble)});
  g.op("Add", {"scale.a", "scale.one"}, "scale.a_plus_one");
  g.op("Mul", {"scale.a_plus_one", "scale.half"}, "scale.fraction");
  g.op("Mul", {"scale.fraction", "action_space.range"}, "scale.offset");
  g.op("Add", {"action_space.low", "scale.offset"}, "scale.action");
  g.op("Cast", {"scale.action"}, "action", {int_attribute("to", kFloat)});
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
  const Space& box = policy.action_space();
  const int action_dim = box.size();
  Graph g;
  std::string x;
  if (const auto* mlp = dynamic_cast<const nn::Mlp*>(&policy.network())) {
    x = write_mlp(g, deterministic_network(policy.head(), *mlp, action_dim), "observation");
  } else {
    x = ChainWriter(g, policy.network()).write(policy.input_shape(), "observation");
    if (policy.head().kind == PolicyHead::Kind::kTanhGaussian) {  // tanh of the mean, the first action_dim outputs
      x = g.op("Slice", {x, g.constant<int64_t>("mean.starts", {1}, {0}), g.constant<int64_t>("mean.ends", {1}, {action_dim}),
                         g.constant<int64_t>("mean.axes", {1}, {1})},
               "mean");
      x = g.op("Tanh", {x}, "mean.Tanh");
    }
  }
  write_action_scaling(g, x, box);

  Message graph;
  for (const auto& m : g.nodes) graph.message(1, m);  // node
  graph.bytes(2, "polyak_actor");  // name
  for (const auto& m : g.initializers) graph.message(5, m);  // initializer
  graph.bytes(10, "observation (batch x obs_dim) -> action (batch x action_dim) in environment units");  // doc_string
  graph.message(11, batch_value("observation", policy.network().input_size()));  // input
  graph.message(12, batch_value("action", action_dim));  // output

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
