#include "learner/divergence.h"

#include <cmath>
#include <span>

namespace polyak::learner {
namespace {

std::string at_update(uint64_t update) { return "learner diverged at update " + std::to_string(update) + ": "; }

// Index of the first NaN or infinite value, or -1.
long first_non_finite(std::span<const float> values) {
  for (size_t i = 0; i < values.size(); ++i) {
    if (!std::isfinite(values[i])) return long(i);
  }
  return -1;
}

void check_values(std::string_view what, std::span<const float> values, uint64_t update, std::string_view before) {
  if (const long i = first_non_finite(values); i >= 0) {
    throw Diverged(at_update(update) + std::string(what) + "[" + std::to_string(i) + "] is " +
                   std::to_string(values[size_t(i)]) + " (not finite); stopped before " + std::string(before) +
                   ", so nothing of it was written or sent");
  }
}

// Walks the state a checkpoint would store, checking each array as it is named.
class FiniteStateCheck : public StateWriter {
 public:
  FiniteStateCheck(uint64_t update, std::string_view before) : update_(update), before_(before) {}
  void network(std::string_view name, const nn::Trainable& net) override {
    check_values("parameter of network " + std::string(name), net.params(), update_, before_);
    check_values("statistic of network " + std::string(name), net.state(), update_, before_);
  }
  void optimizer(std::string_view name, const nn::Adam& adam) override {
    check_values("first moment of optimiser " + std::string(name), adam.first_moment(), update_, before_);
    check_values("second moment of optimiser " + std::string(name), adam.second_moment(), update_, before_);
  }
  void vector(std::string_view name, std::span<const float> values) override {
    check_values("parameter " + std::string(name), values, update_, before_);
  }
  void rng(const Rng&) override {}
  void updates(uint64_t) override {}

 private:
  uint64_t update_;
  std::string_view before_;
};

}  // namespace

void check_update(const UpdateStats& s, uint64_t update) {
  auto check = [&](const char* name, double value) {
    if (std::isfinite(value)) return;
    throw Diverged(at_update(update) + name + " is " + std::to_string(value) +
                   " (not finite); stopped before publishing, evaluating or checkpointing its weights");
  };
  check("critic loss", s.critic_loss);
  check("mean Q", s.q_mean);
  if (s.actor_updated) check("actor loss", s.actor_loss);
}

void check_policy(const nn::Model& policy, uint64_t update, std::string_view before) {
  check_values("parameter of the policy network", policy.params(), update, before);
  check_values("statistic of the policy network", policy.state(), update, before);
}

void check_state(const Algorithm& algorithm, std::string_view before) {
  FiniteStateCheck check(algorithm.updates(), before);
  algorithm.save(check);
}

}  // namespace polyak::learner
