#include "common/nn/tensor_io.h"

#include <cmath>
#include <cstring>

#include "common/bus.h"
#include "common/wire.h"

namespace polyak::nn {
namespace {

void write_tensor(const std::string& name, std::initializer_list<uint32_t> shape, const float* values, size_t n,
                  proto::Tensor::Builder t) {
  t.setName(name);
  auto s = t.initShape(unsigned(shape.size()));
  unsigned i = 0;
  for (uint32_t d : shape) s.set(i++, d);
  wire::copy_into(t.initValues(unsigned(n)), {values, n});
}

// The tensor called `name` in `list`, checked against `shape`.
std::span<const float> find(capnp::List<proto::Tensor>::Reader list, const std::string& name,
                            std::initializer_list<uint32_t> shape) {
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

void write_tensors(const Mlp& net, const std::string& prefix, capnp::List<proto::Tensor>::Builder list, unsigned first) {
  for (int l = 0; l < net.num_layers(); ++l) {
    const auto w = net.weight(l);
    const auto b = net.bias(l);
    const std::string base = prefix + "." + std::to_string(l);
    write_tensor(base + ".weight", {uint32_t(w.rows()), uint32_t(w.cols())}, w.data(), size_t(w.size()), list[first + 2 * unsigned(l)]);
    write_tensor(base + ".bias", {uint32_t(b.size())}, b.data(), size_t(b.size()), list[first + 2 * unsigned(l) + 1]);
  }
}

void write_vector(std::span<const float> values, const std::string& name, proto::Tensor::Builder out) {
  write_tensor(name, {uint32_t(values.size())}, values.data(), values.size(), out);
}

void read_tensors(Mlp& net, const std::string& prefix, capnp::List<proto::Tensor>::Reader list) {
  // Validate everything first, so a bad message leaves the network untouched.
  std::vector<std::pair<std::span<const float>, std::span<const float>>> found;
  found.reserve(size_t(net.num_layers()));
  for (int l = 0; l < net.num_layers(); ++l) {
    const std::string base = prefix + "." + std::to_string(l);
    const auto w = net.weight(l);
    found.emplace_back(find(list, base + ".weight", {uint32_t(w.rows()), uint32_t(w.cols())}),
                       find(list, base + ".bias", {uint32_t(w.rows())}));
  }
  for (int l = 0; l < net.num_layers(); ++l) {
    std::memcpy(net.weight(l).data(), found[size_t(l)].first.data(), found[size_t(l)].first.size_bytes());
    std::memcpy(net.bias(l).data(), found[size_t(l)].second.data(), found[size_t(l)].second.size_bytes());
  }
}

void read_vector(std::span<float> out, const std::string& name, capnp::List<proto::Tensor>::Reader list) {
  const auto v = find(list, name, {uint32_t(out.size())});
  std::memcpy(out.data(), v.data(), v.size_bytes());
}

}  // namespace polyak::nn
