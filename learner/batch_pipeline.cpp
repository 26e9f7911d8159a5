#include "learner/batch_pipeline.h"

#include <immintrin.h>
#include <pthread.h>
#include <spdlog/spdlog.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <stdexcept>
#include <string>

#include "common/affinity.h"
#include "common/clock.h"

namespace polyak::learner {

namespace {

// The I/O thread waits at most this long for replies or for a slot to come back, so
// returned priorities leave within it.
constexpr int kIoWaitMs = 2;
constexpr double kStatsEverySeconds = 0.2;
// Ready batches the I/O thread keeps ahead of the compute thread (besides the sampler's
// `prefetch` requests in flight, whose replies the sampler holds itself).
constexpr size_t kReadyAhead = 1;

// The ready ones, the one the compute thread trains on, and one handed back whose
// priorities are still to be sent.
size_t pool_size() { return kReadyAhead + 2; }

// Keeps the I/O thread off the compute thread's CPU, so it never preempts an update.
void pin_off(int compute_cpu) {
  const int cpus = cpu_count();
  if (compute_cpu < 0 || cpus < 2) return;
  std::vector<int> others;
  for (int c = 0; c < cpus; ++c) {
    if (c != compute_cpu) others.push_back(c);
  }
  if (!pin_to_cpus(others)) spdlog::warn("could not pin the learner's replay I/O thread off CPU {}", compute_cpu);
}

}  // namespace

// The rings together hold every slot of the pool at most once, so neither overflows.
void BatchPipeline::SlotRing::push(BatchSlot* slot) {
  slots_[(head_ + size_) % slots_.size()] = slot;
  ++size_;
}

BatchSlot* BatchPipeline::SlotRing::pop() {
  BatchSlot* slot = slots_[head_];
  head_ = (head_ + 1) % slots_.size();
  --size_;
  return slot;
}

BatchPipeline::BatchPipeline(zmq::context_t& context, const BatchPipelineOptions& options)
    : options_(options), ready_(pool_size()), returned_(pool_size()) {
  const auto& s = options.sampler;
  if (s.batch_size < 1 || s.prefetch < 1) throw std::invalid_argument("batch pipeline needs batch_size >= 1 and prefetch >= 1");
  pool_.reserve(pool_size());
  for (size_t i = 0; i < pool_size(); ++i) pool_.emplace_back(s.obs_dim, s.action_dim, s.batch_size);
  io_thread_ = std::thread([this, &context] { run_io(context); });
  std::unique_lock lock(mutex_);
  ready_cv_.wait(lock, [&] { return started_; });
  // Only a failure to make the sampler is the constructor's; one from serving (a shard that
  // refused already, if this thread woke late) surfaces from next() as always.
  if (sampler_failed_) {
    lock.unlock();
    io_thread_.join();
    std::rethrow_exception(error_);
  }
}

BatchPipeline::~BatchPipeline() {
  {
    std::lock_guard lock(mutex_);
    stop_ = true;
  }
  io_cv_.notify_all();
  io_thread_.join();
}

void BatchPipeline::run_io(zmq::context_t& context) {
  pthread_setname_np(pthread_self(), "replay-io");  // as top -H and /proc show it
  pin_off(options_.compute_cpu);
  try {
    replay::ReplaySampler sampler(context, options_.sampler);
    {
      std::lock_guard lock(mutex_);
      started_ = true;
    }
    ready_cv_.notify_all();
    serve(sampler);
  } catch (...) {
    std::lock_guard lock(mutex_);
    error_ = std::current_exception();
    sampler_failed_ = !started_;
    started_ = true;
    ready_cv_.notify_all();
  }
}

// Allocates nothing per batch: slots come from the pool, the list of slots to fill is reserved for
// all of them, and the rings are fixed.
void BatchPipeline::serve(replay::ReplaySampler& sampler) {
  std::vector<BatchSlot*> to_fill;  // this thread's own
  to_fill.reserve(pool_.size());
  for (auto& slot : pool_) to_fill.push_back(&slot);
  double last_stats_request = 0;
  for (;;) {
    BatchSlot* returned = nullptr;
    bool fill = false;
    {
      std::unique_lock lock(mutex_);
      // Nothing to fill, or a batch already waits: sleep until a slot comes back, waking
      // briefly for the stats.
      if (to_fill.empty() || ready_.size() >= kReadyAhead) {
        io_cv_.wait_for(lock, std::chrono::milliseconds(kIoWaitMs), [&] {
          return stop_ || !returned_.empty() || (!to_fill.empty() && ready_.size() < kReadyAhead);
        });
      }
      if (stop_) return;
      if (!returned_.empty()) returned = returned_.pop();
      fill = !to_fill.empty() && ready_.size() < kReadyAhead;
    }
    if (returned) {  // priorities first: the shards should draw with the newest
      if (returned->send_priorities) sampler.update_priorities(returned->batch, returned->priorities);
      to_fill.push_back(returned);
      continue;
    }
    if (fill) {
      BatchSlot* slot = to_fill.back();
      const bool filled = sampler.next(slot->batch, kIoWaitMs);
      publish_counters(sampler);
      if (filled) {
        if (options_.prioritized) replay::set_importance_weights(slot->batch, beta_at(sampler.env_steps()));
        to_fill.pop_back();
        {
          std::lock_guard lock(mutex_);
          ready_.push(slot);
          ready_count_.store(ready_.size(), std::memory_order_release);
        }
        ready_cv_.notify_one();
      }
    }
    if (now_seconds() - last_stats_request > kStatsEverySeconds) {
      // Counters of every shard, also those no batch drew from and while nothing can be
      // sampled (replay below min size, or actors done).
      sampler.request_stats();
      last_stats_request = now_seconds();
    }
  }
}

void BatchPipeline::publish_counters(const replay::ReplaySampler& sampler) {
  env_steps_.store(sampler.env_steps(), std::memory_order_relaxed);
  replay_size_.store(sampler.replay_size(), std::memory_order_relaxed);
}

double BatchPipeline::beta_at(uint64_t env_steps) const {
  const double f = std::min(1.0, double(env_steps) / double(options_.total_env_steps));
  return options_.importance_exponent + (1.0 - options_.importance_exponent) * f;
}

BatchSlot* BatchPipeline::next(int timeout_ms) {
  const double start = now_seconds();
  // The compute thread has its core to itself: spin a little before sleeping, so that a
  // batch arriving within microseconds costs no wake-up.
  while (ready_count_.load(std::memory_order_acquire) == 0 && now_seconds() - start < 200e-6) _mm_pause();
  std::unique_lock lock(mutex_);
  ready_cv_.wait_for(lock, std::chrono::milliseconds(timeout_ms), [&] { return error_ != nullptr || !ready_.empty(); });
  waited_s_ += now_seconds() - start;
  if (error_) std::rethrow_exception(error_);
  if (ready_.empty()) return nullptr;
  BatchSlot* slot = ready_.pop();
  ready_count_.store(ready_.size(), std::memory_order_release);
  lock.unlock();
  io_cv_.notify_one();  // room for the next ready batch: fill it while this one trains
  return slot;
}

void BatchPipeline::done(BatchSlot* slot, bool send_priorities) {
  // Checked here too (the sampler checks again), so that the error is the learner's.
  size_t bad = slot->priorities.size();
  for (size_t i = 0; send_priorities && i < slot->priorities.size(); ++i) {
    if (!(std::isfinite(slot->priorities[i]) && slot->priorities[i] >= 0)) {
      bad = i;
      break;
    }
  }
  const bool valid = bad == slot->priorities.size();
  const double bad_value = valid ? 0.0 : slot->priorities[bad];  // read before the slot goes back
  {
    std::lock_guard lock(mutex_);
    slot->send_priorities = send_priorities && valid;
    returned_.push(slot);
  }
  io_cv_.notify_one();
  if (!valid) {
    throw std::invalid_argument("learner priority of batch column " + std::to_string(bad) + " is " +
                                std::to_string(bad_value) +
                                "; priorities must be finite and >= 0 (did the critic diverge?)");
  }
}

}  // namespace polyak::learner
