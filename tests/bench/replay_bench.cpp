// Replay shard throughput over real sockets (ipc and loopback tcp), through the real
// clients: ReplayWriter inserts (256 transitions per message, 8 or more messages in
// flight per shard) and ReplaySampler samples (batches of 256, 4 in flight). Item sizes: Pendulum-v1
// (3 obs + 1 action floats) and BipedalWalker-v3 (24 + 4); the window is the messages in
// flight per shard (8 unless the name says otherwise). Durability: none, os (journal
// written before each acknowledgement, no fsync) and fsync (group-committed fdatasync).
// Shards run as threads of this process; the rate limiter is wide open. "tcp+curve": loopback
// TCP with CURVE encryption and the ZAP allow-list (common/security.h).
//
//   build/release/bench/replay_bench --benchmark_repetitions=3
//
// Counters: transitions/s and MB/s (payload: 2 obs + action + reward + discount floats
// and 2 flag bytes per transition) over all shards, and per shard.
//
// Images (BM_ImageInsert, BM_ImageSample, BM_ImageShardMemory): CarRacing-sized stacks of 4
// grey 96 x 96 frames (a 2-dim action), as a frame-stacked episode makes them: each
// transition's stacks share all but one frame with their neighbours'. Counters: the wire's
// bytes per transition (insert messages as sent), the shard's stored bytes per transition
// (frames in use x frame + its references), inserts or samples per second, and the resident
// memory a 100,000-transition shard adds (its bound per 100k).
#include <benchmark/benchmark.h>

#include <atomic>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <memory>
#include <string>
#include <thread>
#include <vector>

#include "common/clock.h"
#include "common/rng.h"
#include "actor/envs/wrappers.h"
#include "common/security.h"
#include "replay/sampler.h"
#include "replay/shard_server.h"
#include "replay/stats_query.h"
#include "replay/writer.h"

namespace {
namespace fs = std::filesystem;
using namespace polyak;
using namespace polyak::replay;

constexpr int kBatch = 256;

struct Dims {
  int obs, action;
};
constexpr Dims kPendulum{3, 1}, kBipedal{24, 4};

double item_bytes(Dims d) { return (2.0 * d.obs + d.action + 2) * 4 + 2; }

// S shard threads serving on fresh endpoints; stopped and joined on destruction.
class Shards {
 public:
  Shards(zmq::context_t& context, int count, Dims dims, const std::string& transport, const std::string& durability,
         int64_t capacity, double snapshot_every_s = 3600)
      : root_(fs::temp_directory_path() / ("polyak-replay-bench-" + std::to_string(getpid()))) {
    if (transport == "tcp+curve") {
      const bus::KeyPair server = bus::generate_keypair(), client = bus::generate_keypair();
      server_security_ = std::make_unique<bus::Security>(context, server, std::vector<std::string>{client.public_key},
                                                         std::nullopt, "");
      client_security_ = std::make_unique<bus::Security>(context, std::nullopt, std::vector<std::string>{}, client,
                                                         server.public_key);
    }
    fs::remove_all(root_);
    fs::create_directories(root_);
    for (int s = 0; s < count; ++s) {
      ShardOptions o;
      o.index = s;
      o.endpoint = transport == "ipc" ? "ipc://" + (root_ / ("shard-" + std::to_string(s))).string() : "tcp://127.0.0.1:*";
      o.capacity = capacity;
      o.obs_dim = dims.obs;
      o.action_dim = dims.action;
      o.min_size = 1;
      o.samples_per_insert = 1;
      o.error_buffer = 1e15;  // never blocks: this measures the shard, not the limiter
      o.max_insert_batch = kBatch;
      o.max_sample_batch = kBatch;
      o.security = server_security_.get();
      if (durability != "none") {
        o.data_dir = (root_ / ("data-" + std::to_string(s))).string();
        o.sync = durability == "fsync";
        o.snapshot_every_s = snapshot_every_s;
      }
      servers_.push_back(std::make_unique<ShardServer>(context, o));
      endpoints_.push_back(servers_.back()->endpoint());
    }
    for (auto& server : servers_) threads_.emplace_back([this, s = server.get()] { s->run(stop_); });
  }
  ~Shards() {
    stop_ = true;
    for (auto& t : threads_) t.join();
    servers_.clear();
    fs::remove_all(root_);
  }
  const std::vector<std::string>& endpoints() const { return endpoints_; }
  const bus::Security* client_security() const { return client_security_.get(); }

 private:
  std::unique_ptr<bus::Security> server_security_, client_security_;  // tcp+curve only
  fs::path root_;
  std::atomic<bool> stop_{false};
  std::vector<std::unique_ptr<ShardServer>> servers_;
  std::vector<std::string> endpoints_;
  std::vector<std::thread> threads_;
};

// One batch of random transitions, reused for every insert.
struct Items {
  explicit Items(Dims d) : dims(d), obs(size_t(kBatch) * d.obs), next(obs.size()), action(size_t(kBatch) * d.action) {
    Rng rng(1);
    for (auto& x : obs) x = float(rng.uniform(-1, 1));
    for (auto& x : next) x = float(rng.uniform(-1, 1));
    for (auto& x : action) x = float(rng.uniform(-1, 1));
  }
  TransitionView at(int i) const {
    const size_t od = size_t(dims.obs), ad = size_t(dims.action);
    return {std::span(obs).subspan(i * od, od), std::span(action).subspan(i * ad, ad), 0.5f, 0.99f,
            std::span(next).subspan(i * od, od), false, false};
  }
  Dims dims;
  std::vector<float> obs, next, action;
};

void report(benchmark::State& state, double transitions, double seconds, Dims dims, int shards) {
  state.counters["transitions/s"] = transitions / seconds;
  state.counters["MB/s"] = transitions * item_bytes(dims) / seconds / 1e6;
  state.counters["per_shard_transitions/s"] = transitions / seconds / shards;
}

void BM_Insert(benchmark::State& state, std::string transport, Dims dims, std::string durability, int shards,
               int in_flight) {
  zmq::context_t context(1);
  Shards servers(context, shards, dims, transport, durability, 1 << 20);
  WriterOptions w;
  w.endpoints = servers.endpoints();
  w.obs_dim = dims.obs;
  w.action_dim = dims.action;
  w.send_batch = kBatch;
  w.max_in_flight = in_flight;
  w.security = servers.client_security();
  ReplayWriter writer(context, w);
  const Items items(dims);
  std::atomic<bool> never{false};
  const double t0 = now_seconds();
  for (auto _ : state) {
    for (int i = 0; i < kBatch; ++i) {
      while (writer.blocked()) writer.wait(1);
      writer.add(items.at(i));
    }
  }
  writer.flush(never);  // counted: a transition is inserted once it is acknowledged
  report(state, double(writer.acknowledged_transitions()), now_seconds() - t0, dims, shards);
}

void BM_Sample(benchmark::State& state, std::string transport, Dims dims, int shards) {
  zmq::context_t context(1);
  Shards servers(context, shards, dims, transport, "none", 1 << 17);
  {
    WriterOptions w;
    w.endpoints = servers.endpoints();
    w.obs_dim = dims.obs;
    w.action_dim = dims.action;
    w.send_batch = kBatch;
    w.security = servers.client_security();
    ReplayWriter writer(context, w);
    const Items items(dims);
    for (int n = 0; n < (100000 / kBatch) * kBatch; ++n) {
      while (writer.blocked()) writer.wait(1);
      writer.add(items.at(n % kBatch));
    }
    std::atomic<bool> never{false};
    writer.flush(never);
  }
  SamplerOptions so;
  so.endpoints = servers.endpoints();
  so.batch_size = kBatch;
  so.obs_dim = dims.obs;
  so.action_dim = dims.action;
  so.prefetch = 4;
  so.security = servers.client_security();
  ReplaySampler sampler(context, so);
  Batch batch(dims.obs, dims.action, kBatch);
  if (!sampler.next(batch, 5000)) state.SkipWithError("no first batch");
  const double t0 = now_seconds();
  uint64_t batches = 0;
  for (auto _ : state) {
    if (!sampler.next(batch, 5000)) {
      state.SkipWithError("sample timed out");
      break;
    }
    ++batches;
  }
  report(state, double(batches) * kBatch, now_seconds() - t0, dims, shards);
}

// The serving loop's longest pause to start a snapshot (rotate the journal, fork) with a
// full shard of 2^20 transitions, while a writer keeps inserting: the child writes the
// state, the loop goes on. Reported by the shard (ReplayStats.snapshotPauseSeconds).
void BM_SnapshotPause(benchmark::State& state, Dims dims) {
  zmq::context_t context(1);
  Shards servers(context, 1, dims, "ipc", "os", 1 << 20, /*snapshot_every_s=*/0.3);
  WriterOptions w;
  w.endpoints = servers.endpoints();
  w.obs_dim = dims.obs;
  w.action_dim = dims.action;
  w.send_batch = kBatch;
  w.max_in_flight = 8;
  ReplayWriter writer(context, w);
  const Items items(dims);
  const double t0 = now_seconds();
  for (auto _ : state) {
    for (int i = 0; i < kBatch; ++i) {
      while (writer.blocked()) writer.wait(1);
      writer.add(items.at(i));
    }
  }
  // Keep inserting for 3 s after the table is full, so several snapshots of it happen.
  const double until = now_seconds() + 3.0;
  for (int i = 0; now_seconds() < until; i = (i + 1) % kBatch) {
    while (writer.blocked()) writer.wait(1);
    writer.add(items.at(i));
  }
  std::atomic<bool> never{false};
  writer.flush(never);
  const std::string stats = query_stats(servers.endpoints()[0], 5000);
  auto field = [&](const std::string& name) {
    const auto at = stats.find(name + ": ");
    return at == std::string::npos ? -1.0 : std::stod(stats.substr(at + name.size() + 2));
  };
  state.counters["max_pause_ms"] = field("snapshotPauseSeconds") * 1e3;
  state.counters["snapshots"] = field("snapshots");
  state.counters["stored"] = field("size");
  state.counters["state_MB"] = field("memoryBytes") / 1e6;
  state.counters["transitions/s"] = double(writer.acknowledged_transitions()) / (now_seconds() - t0);
}

// ---- images ----------------------------------------------------------------------------

constexpr int kFrameBytes = 96 * 96, kStack = 4;
constexpr Dims kCarStack{kStack * kFrameBytes, 2};

// Frames of a real CarRacing-v3 drive in grey (gas 0.3, the steering a slow sine), and the
// transitions of their stacks: step t observes frames t..t+3.
struct ImageItems {
  ImageItems() : frames(size_t(kBatch + kStack) * kFrameBytes), action(size_t(kBatch) * 2, 0.5f) {
    const auto env = make_wrapped_env("CarRacing-v3+gray");
    std::vector<uint8_t> frame(kFrameBytes);
    env->reset_bytes(3, frame);
    for (size_t t = 0; t < size_t(kBatch + kStack); ++t) {
      const float act[3] = {0.3f * std::sin(float(t) * 0.05f), 0.3f, 0.0f};
      env->step_bytes(act, frame);
      std::copy(frame.begin(), frame.end(), frames.begin() + long(t * kFrameBytes));
    }
  }
  TransitionView at(int i) const {
    const size_t od = size_t(kCarStack.obs);
    return {std::span(frames).subspan(size_t(i) * kFrameBytes, od), std::span(action).subspan(size_t(i) * 2, 2), 0.5f,
            0.99f, std::span(frames).subspan(size_t(i + 1) * kFrameBytes, od), false, false};
  }
  std::vector<float> frames, action;
};

ShardOptions image_shard(const std::string& endpoint, int64_t capacity) {
  ShardOptions o;
  o.endpoint = endpoint;
  o.capacity = capacity;
  o.obs_dim = kCarStack.obs;
  o.action_dim = kCarStack.action;
  Space space;
  space.dtype = Dtype::kUint8;
  space.shape = {kStack, 96, 96, 1};
  space.frames = kStack;
  o.frames = frame_layout(space, capacity, 0, kBatch, 1);
  o.min_size = 1;
  o.error_buffer = 1e15;
  o.max_insert_batch = kBatch;
  o.max_sample_batch = kBatch;
  return o;
}

WriterOptions image_writer(const std::string& endpoint, bool compress) {
  WriterOptions w;
  w.compress_frames = compress;
  w.endpoints = {endpoint};
  w.obs_dim = kCarStack.obs;
  w.frame_bytes = kFrameBytes;
  w.action_dim = kCarStack.action;
  w.send_batch = kBatch;
  w.max_in_flight = 8;
  return w;
}

double stat(const std::string& stats, const std::string& name) {
  const auto at = stats.find(name + ": ");
  return at == std::string::npos ? -1.0 : std::stod(stats.substr(at + name.size() + 2));
}

// Writes `transitions` through a writer into one shard; returns the seconds it took.
double write_images(zmq::context_t& context, const std::string& endpoint, int64_t transitions, double* wire_bytes,
                    bool compress = true) {
  ReplayWriter writer(context, image_writer(endpoint, compress));
  const ImageItems items;
  const double t0 = now_seconds();
  for (int64_t n = 0; n < transitions; ++n) {
    while (writer.blocked()) writer.wait(1);
    writer.add(items.at(int(n % kBatch)));
  }
  std::atomic<bool> never{false};
  writer.flush(never);
  if (wire_bytes) *wire_bytes = double(writer.sent_bytes()) / double(writer.acknowledged_transitions());
  return now_seconds() - t0;
}

void report_storage(benchmark::State& state, const std::string& endpoint) {
  const std::string stats = query_stats(endpoint, 5000);
  const double size = stat(stats, "size"), frames = stat(stats, "framesInUse");
  // Its references: a frame base and 2 x 4 indices; actions, reward, discount, flags, key, origin.
  const double references = 8 + 2 * kStack * 4 + (kCarStack.action + 2) * 4 + 2 + 16;
  state.counters["stored_bytes/transition"] = (frames * kFrameBytes + size * references) / size;
  state.counters["float_stacks_bytes/transition"] = (2.0 * kCarStack.obs + kCarStack.action + 2) * 4 + 2 + 16;
}

void BM_ImageInsert(benchmark::State& state) {
  zmq::context_t context(1);
  ShardServer server(context, image_shard("tcp://127.0.0.1:*", 1 << 16));
  std::atomic<bool> stop{false};
  std::thread serving([&] { server.run(stop); });
  double seconds = 0, wire = 0;
  for (auto _ : state) seconds += write_images(context, server.endpoint(), 1 << 15, &wire, state.range(0) != 0);
  state.counters["transitions/s"] = double(state.iterations()) * (1 << 15) / seconds;
  state.counters["wire_bytes/transition"] = wire;
  report_storage(state, server.endpoint());
  stop = true;
  serving.join();
}

void BM_ImageSample(benchmark::State& state) {
  zmq::context_t context(1);
  ShardServer server(context, image_shard("tcp://127.0.0.1:*", 1 << 16));
  std::atomic<bool> stop{false};
  std::thread serving([&] { server.run(stop); });
  write_images(context, server.endpoint(), 1 << 16, nullptr);
  SamplerOptions so;
  so.endpoints = {server.endpoint()};
  so.batch_size = int(state.range(0));
  so.obs_dim = kCarStack.obs;
  so.action_dim = kCarStack.action;
  so.frame_bytes = kFrameBytes;
  so.prefetch = 2;
  ReplaySampler sampler(context, so);
  Batch batch(kCarStack.obs, kCarStack.action, so.batch_size);
  if (!sampler.next(batch, 5000)) state.SkipWithError("no first batch");
  const double t0 = now_seconds();
  for (auto _ : state) {
    if (!sampler.next(batch, 5000)) {
      state.SkipWithError("sample timed out");
      break;
    }
  }
  state.counters["batches/s"] = double(state.iterations()) / (now_seconds() - t0);
  state.counters["transitions/s"] = double(state.iterations()) * so.batch_size / (now_seconds() - t0);
  stop = true;
  serving.join();
}

// The resident memory (VmRSS) a 100,000-transition image shard adds once full, with the
// frame capacity `polyak train` derives for it (send_batch 256, 1-step): the bound per 100k.
long resident_kib() {
  std::ifstream status("/proc/self/status");
  std::string line;
  while (std::getline(status, line)) {
    if (line.rfind("VmRSS:", 0) == 0) return std::stol(line.substr(6));
  }
  return -1;
}

void BM_ImageShardMemory(benchmark::State& state) {
  for (auto _ : state) {
    const long before = resident_kib();
    zmq::context_t context(1);
    ShardServer server(context, image_shard("tcp://127.0.0.1:*", 100000));
    std::atomic<bool> stop{false};
    std::thread serving([&] { server.run(stop); });
    write_images(context, server.endpoint(), 120000, nullptr);
    state.counters["resident_GB/100k"] = double(resident_kib() - before) * 1024 / 1e9;
    report_storage(state, server.endpoint());
    stop = true;
    serving.join();
  }
}

BENCHMARK(BM_ImageInsert)->ArgName("zstd")->Arg(0)->Arg(1)->Iterations(4)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK(BM_ImageSample)->Arg(64)->Arg(256)->Iterations(400)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK(BM_ImageShardMemory)->Iterations(1)->Unit(benchmark::kSecond)->UseRealTime();

constexpr int kInsertIterations = 4000;  // x 256 = ~1M transitions per run
constexpr int kSampleIterations = 4000;

#define INSERT(name, transport, dims, durability, shards, in_flight)                                          \
  BENCHMARK_CAPTURE(BM_Insert, name, transport, dims, durability, shards, in_flight)->Iterations(kInsertIterations) \
      ->Unit(benchmark::kMillisecond)->UseRealTime()
#define SAMPLE(name, transport, dims, shards) \
  BENCHMARK_CAPTURE(BM_Sample, name, transport, dims, shards)->Iterations(kSampleIterations)->Unit(benchmark::kMillisecond)->UseRealTime()

INSERT(pendulum_ipc_none_1shard, "ipc", kPendulum, "none", 1, 8);
INSERT(pendulum_ipc_os_1shard, "ipc", kPendulum, "os", 1, 8);
INSERT(pendulum_ipc_fsync_1shard, "ipc", kPendulum, "fsync", 1, 8);
INSERT(pendulum_tcp_none_1shard, "tcp", kPendulum, "none", 1, 8);
INSERT(pendulum_tcp_fsync_1shard, "tcp", kPendulum, "fsync", 1, 8);
INSERT(pendulum_tcpcurve_none_1shard, "tcp+curve", kPendulum, "none", 1, 8);
INSERT(pendulum_tcpcurve_os_1shard, "tcp+curve", kPendulum, "os", 1, 8);
INSERT(pendulum_ipc_none_2shards, "ipc", kPendulum, "none", 2, 8);
INSERT(pendulum_ipc_fsync_2shards, "ipc", kPendulum, "fsync", 2, 8);
INSERT(bipedal_ipc_none_1shard, "ipc", kBipedal, "none", 1, 8);
INSERT(bipedal_ipc_fsync_1shard, "ipc", kBipedal, "fsync", 1, 8);
INSERT(bipedal_tcp_none_1shard, "tcp", kBipedal, "none", 1, 8);
INSERT(bipedal_tcp_fsync_1shard, "tcp", kBipedal, "fsync", 1, 8);
INSERT(bipedal_tcpcurve_none_1shard, "tcp+curve", kBipedal, "none", 1, 8);
// Group commit amortises the fsync over what is in flight: many actors (here, one writer
// with a deeper window) make each fdatasync cover more batches.
INSERT(pendulum_ipc_none_1shard_window32, "ipc", kPendulum, "none", 1, 32);
INSERT(pendulum_ipc_fsync_1shard_window32, "ipc", kPendulum, "fsync", 1, 32);
INSERT(pendulum_ipc_fsync_1shard_window128, "ipc", kPendulum, "fsync", 1, 128);
INSERT(bipedal_ipc_none_1shard_window32, "ipc", kBipedal, "none", 1, 32);
INSERT(bipedal_ipc_fsync_1shard_window32, "ipc", kBipedal, "fsync", 1, 32);
INSERT(pendulum_ipc_none_1shard_window128, "ipc", kPendulum, "none", 1, 128);
SAMPLE(pendulum_ipc_1shard, "ipc", kPendulum, 1);
SAMPLE(pendulum_tcp_1shard, "tcp", kPendulum, 1);
SAMPLE(pendulum_ipc_2shards, "ipc", kPendulum, 2);
SAMPLE(bipedal_ipc_1shard, "ipc", kBipedal, 1);
SAMPLE(bipedal_tcp_1shard, "tcp", kBipedal, 1);
SAMPLE(pendulum_tcpcurve_1shard, "tcp+curve", kPendulum, 1);
SAMPLE(bipedal_tcpcurve_1shard, "tcp+curve", kBipedal, 1);

BENCHMARK_CAPTURE(BM_SnapshotPause, pendulum_full_shard, kPendulum)->Iterations(1 << 12)->Unit(benchmark::kSecond)->UseRealTime();
BENCHMARK_CAPTURE(BM_SnapshotPause, bipedal_full_shard, kBipedal)->Iterations(1 << 12)->Unit(benchmark::kSecond)->UseRealTime();

}  // namespace

BENCHMARK_MAIN();
