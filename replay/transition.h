// What flows through replay, without the bus: one transition as the actor emits it, and a
// training batch as the learner consumes it. Algorithm code includes this, never ZeroMQ.
//
// Observations carry their dtype (common/space.h). Float observations travel and are
// stored as float32 values; image observations (uint8) as frames, each kept once: an
// observation is a stack of frames (Space::frames of them, 1 without a frame stack), and a
// transition names its observations' frames by index (replay/table.h, proto/transitions.capnp).
#pragma once

#include <Eigen/Core>

#include <cstdint>
#include <span>
#include <vector>

#include "common/space.h"

namespace polyak::replay {

// One transition's fields, as views into caller memory (obs_dim / action_dim floats).
// Image transitions inserted into a table leave the observations empty and name their
// frames instead: `stack` indices each into the frames of the insert message they came
// with (Table::add_frames).
struct TransitionView {
  std::span<const float> observation;
  std::span<const float> action;
  float reward;
  float discount;
  std::span<const float> next_observation;
  bool terminated;
  bool truncated;
  std::span<const uint32_t> observation_frames = {};
  std::span<const uint32_t> next_observation_frames = {};
};

// How image observations are kept: `stack` frames of `frame_bytes` bytes make an
// observation (obs_dim = stack * frame_bytes values 0..255), and a table keeps up to
// `frame_capacity` frames. frame_bytes 0: float observations.
struct FrameLayout {
  int frame_bytes = 0;
  int stack = 1;
  int64_t frame_capacity = 0;
  bool images() const { return frame_bytes > 0; }
};

// How observations of `space` are kept: float ones as floats (no frames), uint8 images as
// stacks of space.frames frames. `frame_capacity` > 0 is the frames a table keeps; 0 derives
// it for `capacity` transitions arriving `send_batch` to a message with n-step returns of
// `n_step`: each message brings its transitions' newest frames and about stack + n_step
// older ones, and there is room for one more message of frames none of which are shared.
FrameLayout frame_layout(const Space& space, int64_t capacity, int64_t frame_capacity = 0, int send_batch = 1,
                         int n_step = 1);

// A training batch, one column per transition (column-major, features x batch).
struct Batch {
  Eigen::MatrixXf obs;       // obs_dim x B
  Eigen::MatrixXf actions;   // action_dim x B, normalised to [-1, 1]
  Eigen::RowVectorXf rewards;    // 1 x B
  Eigen::RowVectorXf discounts;  // 1 x B: gamma^n, 0 when terminated
  Eigen::MatrixXf next_obs;  // obs_dim x B
  Eigen::RowVectorXf weights;    // 1 x B: importance weights (all 1 for uniform replay)
  Dtype obs_dtype = Dtype::kFloat32;  // of the observations as stored (converted to float here)
  // Where each column came from, for priority updates.
  std::vector<uint64_t> keys;    // the item's key in its shard
  std::vector<int> shards;       // the shard
  std::vector<double> probabilities;  // chance one draw picked it, over all shards
  uint64_t replay_size = 0;      // items stored in all shards when drawn
  // The chance one draw picks the least likely item stored in any shard that answered (0:
  // not known, e.g. a batch not from the sampler).
  double min_probability = 0;
  Batch(int obs_dim, int action_dim, int batch_size)
      : obs(obs_dim, batch_size), actions(action_dim, batch_size), rewards(batch_size),
        discounts(batch_size), next_obs(obs_dim, batch_size), weights(Eigen::RowVectorXf::Ones(batch_size)),
        keys(batch_size), shards(batch_size), probabilities(batch_size) {}
};

// Importance-sampling weights (Schaul et al. 2016, "Prioritized Experience Replay", §3.4):
// w_i = (N * P(i))^-beta, divided by the largest weight of any stored item, (N * P_min)^-beta
// (their Algorithm 1, line 10), so that they only scale updates down and mean the same from
// batch to batch: w_i = (P_min / P(i))^beta. P_min is batch.min_probability, lowered to the
// batch's own smallest P(i) if that is smaller (or if it is not known: then the batch's
// largest weight normalises, as some implementations do). Written into batch.weights.
void set_importance_weights(Batch& batch, double beta);

}  // namespace polyak::replay
