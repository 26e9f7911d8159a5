#include "learner/shared_encoder.h"

#include <algorithm>
#include <stdexcept>
#include <string>
#include <utility>

namespace polyak::learner {
namespace {

// The rule's state under "head.": its names stay its own, apart from the encoder's.
constexpr const char* kRulePrefix = "head.";

class PrefixedWriter final : public StateWriter {
 public:
  explicit PrefixedWriter(StateWriter& out) : out_(out) {}
  void network(std::string_view name, const nn::Trainable& net) override { out_.network(kRulePrefix + std::string(name), net); }
  void optimizer(std::string_view name, const nn::Adam& adam) override { out_.optimizer(kRulePrefix + std::string(name), adam); }
  void vector(std::string_view name, std::span<const float> values) override {
    out_.vector(kRulePrefix + std::string(name), values);
  }
  void rng(const Rng& rng) override { out_.rng(rng); }
  void updates(uint64_t count) override { out_.updates(count); }

 private:
  StateWriter& out_;
};

class PrefixedReader final : public StateReader {
 public:
  explicit PrefixedReader(const StateReader& in) : in_(in) {}
  void network(std::string_view name, nn::Trainable& net) const override { in_.network(kRulePrefix + std::string(name), net); }
  void optimizer(std::string_view name, nn::Adam& adam) const override { in_.optimizer(kRulePrefix + std::string(name), adam); }
  void vector(std::string_view name, std::span<float> values) const override {
    in_.vector(kRulePrefix + std::string(name), values);
  }
  void rng(Rng& rng) const override { in_.rng(rng); }
  uint64_t updates() const override { return in_.updates(); }

 private:
  const StateReader& in_;
};

}  // namespace

SharedEncoder::SharedEncoder(std::unique_ptr<nn::Model> encoder, std::unique_ptr<Algorithm> rule,
                             std::unique_ptr<nn::Model> policy, double learning_rate, int action_dim, int batch_size)
    : encoder_(std::move(encoder)),
      rule_(std::move(rule)),
      policy_(std::move(policy)),
      adam_(encoder_->num_params(), nn::AdamOptions{.learning_rate = learning_rate}),
      features_(encoder_->output_size(), action_dim, batch_size) {
  const nn::Model& head = rule_->policy();
  if (head.input_size() != encoder_->output_size() || policy_->input_size() != encoder_->input_size() ||
      policy_->params().size() != encoder_->params().size() + head.params().size() ||
      policy_->state().size() != encoder_->state().size() + head.state().size()) {
    throw std::invalid_argument("shared encoder: the encoder " + encoder_->describe() + ", the actor " + head.describe() +
                                " and the policy " + policy_->describe() + " do not fit together");
  }
}

UpdateStats SharedEncoder::update(const replay::Batch& batch) {
  features_.next_obs = encoder_->forward(batch.next_obs, nn::Mode::kEval);
  features_.obs = encoder_->forward(batch.obs, nn::Mode::kTrain);  // kept for the backward pass
  features_.actions = batch.actions;
  features_.rewards = batch.rewards;
  features_.discounts = batch.discounts;
  features_.weights = batch.weights;
  const UpdateStats stats = rule_->update(features_);
  encoder_->backward(rule_->observation_grad());
  adam_.step(encoder_->params(), encoder_->grads());
  return stats;
}

const nn::Model& SharedEncoder::policy() const {
  const nn::Model& head = rule_->policy();
  const auto params = policy_->params(), state = policy_->state();
  std::ranges::copy(head.params(), std::ranges::copy(encoder_->params(), params.begin()).out);
  std::ranges::copy(head.state(), std::ranges::copy(encoder_->state(), state.begin()).out);
  return *policy_;
}

void SharedEncoder::save(StateWriter& out) const {
  out.network("actor", policy());
  out.network("encoder", *encoder_);
  out.optimizer("adam_encoder", adam_);
  PrefixedWriter rule_out(out);
  rule_->save(rule_out);
}

void SharedEncoder::restore(const StateReader& in) {
  in.network("encoder", *encoder_);
  in.optimizer("adam_encoder", adam_);
  rule_->restore(PrefixedReader(in));
}

}  // namespace polyak::learner
