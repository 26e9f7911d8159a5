// A shared encoder in front of an update rule (DrQ-v2, Yarats et al. 2021, §3.2: one
// convolutional encoder whose output both the actor and the critic read, updated by the
// critic's loss alone, the actor's gradient stopped at its output; no target encoder). The
// rule (TD3/DDPG, SAC, D4PG) is unchanged: it sees the encoder's output as its observations.
//
// One update on a batch (s, a, r, d, s'):
//   h' = E(s')  in evaluation mode, as target networks run (DrQ-v2 encodes s' with the
//               online encoder, without gradient);
//   h  = E(s)   in training mode;
//   the rule's update on (h, a, r, d, h'), which keeps dL/dh of its critic loss summed over
//   its critics (Algorithm::observation_grad);
//   E back-propagates dL/dh, and one Adam step at learner.critic_lr.
// Without it every network runs its own trunk over every image: an update of TD3 ran the
// convolutions over a batch seven times forward and three times backward; with it twice
// forward and once backward.
//
// The policy the actors run is one chain, the encoder's layers then the actor's
// (common/policy_head.h, policy_model_spec); its parameters and state are the encoder's
// then the actor's, copied together whenever policy() is asked for (publishing,
// evaluation, checkpoints). State: "actor" is that chain (what load_policy reads),
// "encoder" and "adam_encoder", then the rule's own under "head." ("head.critic0", ...).
#pragma once

#include <memory>

#include "common/nn/adam.h"
#include "common/nn/model.h"
#include "learner/algorithm.h"
#include "replay/transition.h"

namespace polyak::learner {

class SharedEncoder final : public Algorithm {
 public:
  // `encoder`: initialised; `rule`: made for the encoder's output as its observation with
  // NetworkLayers::encoded; `policy`: the chain of both (parameters overwritten here).
  // Throws std::invalid_argument if the sizes do not fit together.
  SharedEncoder(std::unique_ptr<nn::Model> encoder, std::unique_ptr<Algorithm> rule, std::unique_ptr<nn::Model> policy,
                double learning_rate, int action_dim, int batch_size);

  UpdateStats update(const replay::Batch& batch) override;
  const Eigen::RowVectorXf& td_errors() const override { return rule_->td_errors(); }
  uint64_t updates() const override { return rule_->updates(); }
  const nn::Model& policy() const override;

  void save(StateWriter& out) const override;
  void restore(const StateReader& in) override;

  const nn::Model& encoder() const { return *encoder_; }
  const Algorithm& rule() const { return *rule_; }

 private:
  std::unique_ptr<nn::Model> encoder_;
  std::unique_ptr<Algorithm> rule_;
  std::unique_ptr<nn::Model> policy_;  // encoder then actor, refreshed by policy()
  nn::Adam adam_;
  replay::Batch features_;  // the batch as the rule sees it: h, a, r, d, h', w
};

}  // namespace polyak::learner
