// Any bytes as a shard's reply to the learner's replay sampler (two shards, batches of 4,
// two batches in flight; shard 1 has answered its part of the first): applied or dropped
// (and counted); never crashes. A dropped reply changes nothing, the shards' counters stay
// consistent, and a batch the sampler completes holds only valid transitions.
#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <stdexcept>
#include <string>

#include <spdlog/spdlog.h>
#include <vector>

#include "common/wire.h"
#include "polyak/proto/replay.capnp.h"
#include "replay/sampler.h"
#include "tests/fuzz/reply_sink.h"

namespace {

using polyak::replay::ReplaySampler;

constexpr int kObsDim = 3, kActionDim = 1, kBatch = 4;

// Shard 1's valid answer to request 1 (its half of the first batch).
zmq::message_t shard1_answer() {
  capnp::MallocMessageBuilder message;
  auto s = message.initRoot<polyak::proto::ReplayReply>().initSample();
  s.setRequestId(1);
  s.setShardInserts(10);
  s.setShardSize(10);
  s.setShardMass(10);
  s.setMinWeight(1);
  s.setIncarnation(99);
  auto b = s.initBatch();
  b.setCount(2);
  b.setObsDim(kObsDim);
  b.setActionDim(kActionDim);
  for (auto list : {b.initObservations(2 * kObsDim), b.initNextObservations(2 * kObsDim)}) {
    for (unsigned i = 0; i < list.size(); ++i) list.set(i, 0.5f);
  }
  b.initActions(2 * kActionDim).set(0, -1.0f);
  b.initRewards(2).set(1, -3.0f);
  auto d = b.initDiscounts(2);
  d.set(0, 0.98f);
  d.set(1, 0.98f);
  b.initTerminated(2);
  b.initTruncated(2);
  auto k = s.initKeys(2);
  k.set(0, 3);
  k.set(1, 4);
  auto p = s.initProbabilities(2);
  p.set(0, 0.1);
  p.set(1, 0.1);
  return polyak::bus::to_frame(message);
}

bool finite(const auto& m) { return m.allFinite(); }

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  static polyak::test::ReplySink sink({"inproc://sampler-fuzz-shard-0", "inproc://sampler-fuzz-shard-1"});
  auto& context = sink.context;
  sink.drain();
  polyak::replay::SamplerOptions o;
  o.endpoints = {"inproc://sampler-fuzz-shard-0", "inproc://sampler-fuzz-shard-1"};
  o.batch_size = kBatch;
  o.obs_dim = kObsDim;
  o.action_dim = kActionDim;
  o.prefetch = 2;
  o.seed = 1;
  ReplaySampler sampler(context, o);  // requests 0 (shard 0) and 1 (shard 1), 2 and 3: two draws each
  sampler.handle_reply(1, shard1_answer());
  if (sampler.rejected_replies() != 0) std::abort();

  const uint64_t steps = sampler.env_steps(), size_before = sampler.replay_size();
  const uint64_t stale = sampler.stale_priority_updates(), reissued = sampler.reissued_requests();
  try {
    sampler.handle_reply(0, zmq::message_t(data, size));
  } catch (const std::runtime_error& e) {
    // Only a refusal of a request of ours ends the sampler.
    if (std::strstr(e.what(), "refused a") == nullptr) std::abort();
    return 0;
  }
  if (sampler.rejected_replies() > 1) std::abort();
  if (sampler.rejected_replies() == 1) {
    if (sampler.env_steps() != steps || sampler.replay_size() != size_before ||
        sampler.stale_priority_updates() != stale || sampler.reissued_requests() > reissued + 1) {
      std::abort();
    }
  }
  if (sampler.replay_size() > sampler.env_steps()) std::abort();  // no shard holds more than it got

  polyak::replay::Batch batch(kObsDim, kActionDim, kBatch);
  if (!sampler.next(batch, 0)) return 0;  // shard 0's part still missing
  if (!finite(batch.obs) || !finite(batch.next_obs) || !finite(batch.rewards) || !finite(batch.actions) ||
      batch.actions.cwiseAbs().maxCoeff() > 1 || batch.discounts.minCoeff() < 0 || batch.discounts.maxCoeff() > 1) {
    std::abort();
  }
  for (double p : batch.probabilities) {
    if (!(p > 0 && p <= 1)) std::abort();
  }
  for (int s : batch.shards) {
    if (s < 0 || s > 1) std::abort();
  }
  // Whatever the shards claim as their least weight, the importance weights are in [0, 1]
  // (a claimed least weight far below every drawn one may round them to 0, never above 1).
  if (!(batch.min_probability >= 0)) std::abort();
  polyak::replay::set_importance_weights(batch, 0.5);
  if (!finite(batch.weights) || batch.weights.minCoeff() < 0 || batch.weights.maxCoeff() > 1) std::abort();
  return 0;
}
