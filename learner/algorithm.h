// What the learner loop asks of an update rule. TD3 and DDPG (learner/td3.h), SAC
// (learner/sac.h), D4PG (learner/d4pg.h) and DQN (learner/dqn.h) are behind it: a new one
// is a new file behind it, not a new branch in the loop.
//
// An algorithm owns its networks, target networks, optimisers and random stream, and works
// in normalised action units [-1, 1]. The loop hands it batches (replay/transition.h: no
// bus), takes its TD errors as new priorities, publishes its policy network to the actors
// and evaluates it, and checkpoints it through save/restore.
#pragma once

#include <Eigen/Core>

#include <cstdint>
#include <memory>
#include <span>
#include <string_view>

#include "actor/envs/spec.h"
#include "common/config.h"
#include "common/nn/adam.h"
#include "common/nn/critic_model.h"
#include "common/nn/model.h"
#include "common/rng.h"
#include "replay/transition.h"

namespace polyak::learner {

struct UpdateStats {
  double critic_loss = 0;  // mean over critics of the mean squared Bellman error (D4PG: mean cross-entropy)
  double actor_loss = 0;   // -mean Q(s, mu(s)) at the last actor update (SAC: its own loss)
  double q_mean = 0;       // mean Q1(s, a) of the batch
  bool actor_updated = false;
  // SAC, at an actor update: alpha after it and the entropy -mean log pi of its samples.
  bool has_temperature = false;
  double temperature = 0;
  double entropy = 0;
};

// Where an algorithm writes its whole state, by name (learner/checkpoint.cpp stores it).
// A resumed algorithm must continue exactly as the saved one would have.
class StateWriter {
 public:
  virtual ~StateWriter() = default;
  virtual void network(std::string_view name, const nn::Trainable& net) = 0;
  virtual void optimizer(std::string_view name, const nn::Adam& adam) = 0;
  // A parameter vector that is no network (SAC's log temperature).
  virtual void vector(std::string_view name, std::span<const float> values) = 0;
  virtual void rng(const Rng& rng) = 0;
  virtual void updates(uint64_t count) = 0;
};

// Reads back what a StateWriter was given, in the same order. Throws std::runtime_error
// naming what is missing or does not fit (another architecture).
class StateReader {
 public:
  virtual ~StateReader() = default;
  virtual void network(std::string_view name, nn::Trainable& net) const = 0;
  virtual void optimizer(std::string_view name, nn::Adam& adam) const = 0;
  virtual void vector(std::string_view name, std::span<float> values) const = 0;
  virtual void rng(Rng& rng) const = 0;
  virtual uint64_t updates() const = 0;
};

class Algorithm {
 public:
  virtual ~Algorithm() = default;

  // One update on a batch. Allocates nothing (buffers are sized at construction for the
  // configured batch size).
  virtual UpdateStats update(const replay::Batch& batch) = 0;
  // Per transition of the last update's batch: the absolute TD error before the step
  // (prioritized replay's new priority, before epsilon; D4PG: its cross-entropy).
  virtual const Eigen::RowVectorXf& td_errors() const = 0;
  // Updates done so far (restored with the state).
  virtual uint64_t updates() const = 0;
  // The network the actors act with, read by the algorithm's policy head
  // (common/policy_head.h: TD3 observation -> tanh action in [-1, 1]; SAC -> mean and
  // log-std). It is what the learner publishes and evaluates.
  virtual const nn::Model& policy() const = 0;
  // dL/d(obs) of the last update's critic loss, summed over the critics (obs_dim x B): what
  // a shared encoder in front of the algorithm trains on (learner/shared_encoder.h). Only
  // algorithms made with their options' observation_grad keep it; the others throw
  // std::logic_error.
  virtual const Eigen::MatrixXf& observation_grad() const;

  virtual void save(StateWriter& out) const = 0;
  virtual void restore(const StateReader& in) = 0;
};

// What an algorithm's networks are made of beyond MLPs of its hidden sizes: chains of
// layers (learner.actor_layers, learner.critic_*_layers; common/nn/network.h) and the
// shape of an image observation.
struct NetworkLayers {
  nn::ImageShape observation;  // empty (the default): a vector of the options' obs_dim values
  std::vector<nn::LayerSpec> actor;  // empty: an MLP of the options' hidden sizes
  std::vector<nn::LayerSpec> critic_observation, critic_action, critic;  // critic empty: an MLP over [s; a]
  // The observation is a shared encoder's output (learner/shared_encoder.h): the algorithm
  // keeps dL/d(obs) of its critic loss (Algorithm::observation_grad).
  bool encoded = false;

  nn::ImageShape observation_shape(int obs_dim) const {
    return observation.size() > 0 ? observation : nn::ImageShape{1, 1, obs_dim};
  }
  nn::ModelSpec actor_spec(const std::vector<int>& hidden) const { return {hidden, actor}; }
  nn::CriticSpec critic_spec(const std::vector<int>& hidden) const {
    return {hidden, critic_observation, critic_action, critic};
  }
};

// A run's layers (its learner.*_layers keys) for observations of `observation`'s shape.
NetworkLayers network_layers(const RunConfig& config, nn::ImageShape observation);

// The algorithm of a run (run.algo) for its environment, seeded from the run seed.
std::unique_ptr<Algorithm> make_algorithm(const RunConfig& config, const EnvSpec& env);
// Throws std::invalid_argument naming what in the run's networks does not fit its
// environment or algorithm (a layer that cannot take its input, an output of the wrong
// size or activation), by making its algorithm for batches of one.
void check_networks(const RunConfig& config, const EnvSpec& env);

}  // namespace polyak::learner
