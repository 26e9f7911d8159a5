// The learner's replay I/O on a thread of its own, so the update loop's thread never
// receives, decodes or sends: it takes ready batches and gives them back.
//
// Two threads:
// - The I/O thread ("replay-io", started by the constructor, joined by the destructor)
//   owns the ReplaySampler and its sockets from creation to destruction (ZeroMQ sockets
//   are not thread-safe). It fills free slots with sampled batches (applying importance
//   weights for prioritized replay), queues them as ready, sends the priorities of slots
//   handed back, recycles them, and asks the shards for their counters every 0.2 s.
// - The compute thread (the caller of next() and done(); one thread only) takes a ready
//   slot, trains on it and hands it back.
//
// A fixed pool of 3 slots is allocated up front and travels between the two
// through two bounded rings under one mutex: neither thread allocates per batch. At most
// one batch waits ready, so batches are drawn no further ahead of the update that uses them
// than with the sampler alone plus one (fresh priorities matter to prioritized replay).
//
// Failure: whatever the sampler throws on the I/O thread (a shard refusing a request, a
// bad priority) stops that thread and is rethrown by the compute thread's next next().
#pragma once

#include <atomic>
#include <condition_variable>
#include <cstdint>
#include <exception>
#include <mutex>
#include <thread>
#include <vector>
#include <zmq.hpp>

#include "replay/sampler.h"

namespace polyak::learner {

struct BatchPipelineOptions {
  replay::SamplerOptions sampler;  // sampler.prefetch: batches in flight to the shards
  // Prioritized replay (Schaul et al. 2016): importance exponent beta annealed linearly
  // from importance_exponent to 1 over total_env_steps.
  bool prioritized = false;
  double importance_exponent = 0.4;
  uint64_t total_env_steps = 1;
  // The CPU the compute thread is pinned to (-1: none). The I/O thread is pinned to every
  // other CPU; with no such pin or a single CPU it stays unpinned.
  int compute_cpu = -1;
};

// One batch and the priorities the compute thread computes for it.
struct BatchSlot {
  replay::Batch batch;
  std::vector<double> priorities;  // batch_size values, filled by the compute thread
  bool send_priorities = false;    // set by done()
  BatchSlot(int obs_dim, int action_dim, int batch_size)
      : batch(obs_dim, action_dim, batch_size), priorities(size_t(batch_size), 0.0) {}
};

class BatchPipeline {
 public:
  // Starts the I/O thread and waits until it has made the sampler: throws what the
  // sampler's constructor throws (bad options or endpoints). `context` must outlive the
  // pipeline.
  BatchPipeline(zmq::context_t& context, const BatchPipelineOptions& options);
  // Stops and joins the I/O thread (within a few milliseconds, even while replay is below
  // its min size).
  ~BatchPipeline();
  BatchPipeline(const BatchPipeline&) = delete;
  BatchPipeline& operator=(const BatchPipeline&) = delete;

  // Compute thread. The next ready batch, waiting for at most `timeout_ms`; nullptr on
  // timeout. Rethrows the I/O thread's error, if it stopped on one. Allocates nothing.
  BatchSlot* next(int timeout_ms);

  // Compute thread. Hands `slot` back; with `send_priorities`, slot->priorities go to the
  // shards that served its columns. Throws std::invalid_argument naming a priority that is
  // not finite and >= 0 (the slot is then recycled without sending any). Allocates
  // nothing (unless it throws).
  void done(BatchSlot* slot, bool send_priorities);

  // Any thread: counters as of the I/O thread's latest sampler call.
  uint64_t env_steps() const { return env_steps_.load(std::memory_order_relaxed); }
  uint64_t replay_size() const { return replay_size_.load(std::memory_order_relaxed); }
  // Compute thread: seconds spent waiting in next().
  double waited_seconds() const { return waited_s_; }

 private:
  // A fixed-capacity FIFO of slots; never grows.
  class SlotRing {
   public:
    explicit SlotRing(size_t capacity) : slots_(capacity, nullptr) {}
    bool empty() const { return size_ == 0; }
    size_t size() const { return size_; }
    void push(BatchSlot* slot);
    BatchSlot* pop();

   private:
    std::vector<BatchSlot*> slots_;
    size_t head_ = 0, size_ = 0;
  };

  void run_io(zmq::context_t& context);
  // The I/O thread's loop, once the sampler exists.
  void serve(replay::ReplaySampler& sampler);
  void publish_counters(const replay::ReplaySampler& sampler);
  double beta_at(uint64_t env_steps) const;

  BatchPipelineOptions options_;
  std::vector<BatchSlot> pool_;

  std::mutex mutex_;                   // guards everything below up to the atomics
  std::condition_variable ready_cv_;   // compute thread waits: a ready slot, an error, start-up
  std::condition_variable io_cv_;      // I/O thread waits: a returned slot, stop
  SlotRing ready_;                     // I/O -> compute
  SlotRing returned_;                  // compute -> I/O
  bool started_ = false;               // the sampler exists (or failed to)
  bool sampler_failed_ = false;        // making the sampler threw (error_): the constructor rethrows
  bool stop_ = false;
  std::exception_ptr error_;

  std::atomic<uint64_t> env_steps_{0}, replay_size_{0};
  std::atomic<size_t> ready_count_{0};  // ready_.size(), for the compute thread's spin
  double waited_s_ = 0;
  std::thread io_thread_;
};

}  // namespace polyak::learner
