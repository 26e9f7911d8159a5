// The learner's side of replay: keeps `prefetch` sample requests in flight to every shard
// and assembles one training batch from one reply per shard, so the update loop finds the
// next batch already waiting. Each shard contributes its configured share of the batch;
// with inserts spread evenly over the shards, the union is a uniform draw over all stored
// transitions.
#pragma once

#include <Eigen/Core>
#include <atomic>
#include <cstdint>
#include <deque>
#include <memory>
#include <string>
#include <vector>
#include <zmq.hpp>

#include "common/bus.h"

namespace polyak::replay {

// A training batch, one column per transition (column-major, features x batch).
struct Batch {
  Eigen::MatrixXf obs;       // obs_dim x B
  Eigen::MatrixXf actions;   // action_dim x B, normalised to [-1, 1]
  Eigen::RowVectorXf rewards;    // 1 x B
  Eigen::RowVectorXf discounts;  // 1 x B: gamma^n, 0 when terminated
  Eigen::MatrixXf next_obs;  // obs_dim x B
  Batch(int obs_dim, int action_dim, int batch_size)
      : obs(obs_dim, batch_size), actions(action_dim, batch_size), rewards(batch_size),
        discounts(batch_size), next_obs(obs_dim, batch_size) {}
};

struct SamplerOptions {
  std::vector<std::string> endpoints;  // one per shard
  std::vector<int> shard_batch;        // transitions drawn from each shard per batch
  int obs_dim = 0;
  int action_dim = 0;
  int prefetch = 2;                    // requests in flight per shard
};

class ReplaySampler {
 public:
  ReplaySampler(zmq::context_t& context, const SamplerOptions& options);
  ReplaySampler(const ReplaySampler&) = delete;
  ReplaySampler& operator=(const ReplaySampler&) = delete;

  // Fills `out` with the next batch, waiting for at most `timeout_ms`. Returns false on
  // timeout (no batch: e.g. replay below min size). Throws std::runtime_error on an error
  // reply or a malformed one. Sends the next request to each shard it consumed from.
  bool next(Batch& out, int timeout_ms);

  // Asks every shard for its counters (answered at once, even while samples wait), so
  // env_steps() advances when no sample can be served.
  void request_stats();

  // Environment steps inserted into all shards, as of the latest replies.
  uint64_t env_steps() const;
  uint64_t replay_size() const;
  double waited_seconds() const { return waited_s_; }

 private:
  void request(int shard);
  void receive(int shard);

  SamplerOptions options_;
  std::vector<zmq::socket_t> sockets_;
  std::vector<zmq::pollitem_t> poll_items_;
  std::vector<std::deque<std::unique_ptr<bus::InboundMessage>>> ready_;
  std::vector<uint64_t> shard_inserts_, shard_size_;
  bus::MessageScratch request_scratch_{256};  // sample requests are built without allocating
  uint64_t next_request_id_ = 0;
  double waited_s_ = 0;
};

}  // namespace polyak::replay
