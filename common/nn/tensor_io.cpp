#include "common/nn/tensor_io.h"

#include <cmath>
#include <cstring>

#include "common/bus.h"
#include "common/wire.h"

namespace polyak::nn {
namespace {

void write_tensor(const std::string& name, std::span<const uint32_t> shape, const float* values, size_t n,
                  proto::Tensor::Builder t) {
  t.setName(name);
  auto s = t.initShape(unsigned(shape.size()));
  unsigned i = 0;
  for (uint32_t d : shape) s.set(i++, d);
  wire::copy_into(t.initValues(unsigned(n)), {values, n});
}

// The tensor called `name` in `list`, checked against `shape`.
std::span<const float> find(capnp::List<proto::Tensor>::Reader list, const std::string& name,
                            std::span<const uint32_t> shape) {
  for (auto t : list) {
    if (t.getName() != name.c_str()) continue;
    auto s = t.getShape();
    bool same = s.size() == shape.size();
    unsigned i = 0;
    size_t count = 1;
    for (uint32_t d : shape) {
      same = same && s[i++] == d;
      count *= d;
    }
    if (!same || t.getValues().size() != count) {
      std::string want;
      for (uint32_t d : shape) want += (want.empty() ? "" : "x") + std::to_string(d);
      throw bus::BadMessage("tensor " + name + " has the wrong shape; expected " + want);
    }
    const auto values = wire::floats(t.getValues());
    for (size_t k = 0; k < values.size(); ++k) {
      if (!std::isfinite(values[k])) throw bus::BadMessage("tensor " + name + " holds a non-finite value at " + std::to_string(k));
    }
    return values;
  }
  throw bus::BadMessage("tensor " + name + " is missing");
}

}  // namespace

void write_tensors(const Trainable& net, const std::string& prefix, capnp::List<proto::Tensor>::Builder list, unsigned first) {
  unsigned k = first;
  for (const TensorInfo& t : net.tensors()) {
    const float* values = (t.state ? net.state() : net.params()).data() + t.offset;
    write_tensor(prefix + "." + t.name, t.shape, values, t.size(), list[k++]);
  }
}

void write_vector(std::span<const float> values, const std::string& name, proto::Tensor::Builder out) {
  const uint32_t n = uint32_t(values.size());
  write_tensor(name, std::span<const uint32_t>(&n, 1), values.data(), values.size(), out);
}

void read_tensors(Trainable& net, const std::string& prefix, capnp::List<proto::Tensor>::Reader list) {
  // Validate everything first, so a bad message leaves the network untouched.
  const std::vector<TensorInfo> tensors = net.tensors();
  std::vector<std::span<const float>> found;
  found.reserve(tensors.size());
  for (const TensorInfo& t : tensors) found.push_back(find(list, prefix + "." + t.name, t.shape));
  for (std::size_t i = 0; i < tensors.size(); ++i) {
    float* to = (tensors[i].state ? net.state() : net.params()).data() + tensors[i].offset;
    std::memcpy(to, found[i].data(), found[i].size_bytes());
  }
}

void read_vector(std::span<float> out, const std::string& name, capnp::List<proto::Tensor>::Reader list) {
  const uint32_t n = uint32_t(out.size());
  const auto v = find(list, name, std::span<const uint32_t>(&n, 1));
  std::memcpy(out.data(), v.data(), v.size_bytes());
}

}  // namespace polyak::nn
