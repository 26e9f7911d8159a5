#include "learner/checkpoint.h"

#include <capnp/serialize.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <functional>
#include <sstream>
#include <vector>

#include "actor/envs/wrappers.h"
#include "common/atomic_file.h"
#include "common/bus.h"
#include "common/crc32c.h"
#include "common/nn/tensor_io.h"
#include "polyak/proto/checkpoint.capnp.h"

namespace polyak::learner {
namespace fs = std::filesystem;
namespace {

// The MANIFEST line: "state.bin <size> crc32c:<8 hex digits>".
std::string manifest_text(std::string_view bytes) {
  char text[96];
  std::snprintf(text, sizeof text, "state.bin %zu crc32c:%08x\n", bytes.size(), crc32c(0, bytes.data(), bytes.size()));
  return text;
}

// Reads and verifies DIR/state.bin against DIR/MANIFEST.
kj::Array<capnp::word> read_verified(const fs::path& dir) {
  const fs::path manifest = dir / "MANIFEST";
  if (!fs::exists(manifest)) throw std::runtime_error(dir.string() + " is not a complete checkpoint (no MANIFEST)");
  const std::string bytes = read_file((dir / "state.bin").string());
  const std::string recorded = read_file(manifest.string());
  if (recorded.rfind("state.bin ", 0) != 0) throw std::runtime_error(manifest.string() + ": unexpected content");
  if (recorded.find(" crc32c:") == std::string::npos) {
    // Before 2026-12 a MANIFEST held an FNV-1a hash; this version checks CRC-32C only.
    throw std::runtime_error(manifest.string() + " was written by an older Polyak (no CRC-32C): resume that run "
                             "with the version that wrote it (version.txt), or start a new run");
  }
  if (recorded != manifest_text(bytes)) {
    throw std::runtime_error((dir / "state.bin").string() + " is corrupt (size or CRC-32C differs from MANIFEST: " +
                             recorded.substr(0, recorded.find('\n')) + ")");
  }
  if (bytes.empty() || bytes.size() % sizeof(capnp::word) != 0) {
    throw std::runtime_error((dir / "state.bin").string() + " is empty or not a whole number of 8-byte words");
  }
  auto words = kj::heapArray<capnp::word>(bytes.size() / sizeof(capnp::word));
  std::memcpy(static_cast<void*>(words.begin()), bytes.data(), bytes.size());
  return words;
}

// Reading a checkpoint may traverse a few times its own size (every tensor is looked up by
// name), never more: a corrupt list claiming 2^29 empty elements is refused at once instead
// of being walked (found by tests/fuzz/checkpoint_fuzz).
capnp::ReaderOptions checkpoint_reader_options(size_t words) {
  capnp::ReaderOptions o;
  o.traversalLimitInWords = 8 * uint64_t(words) + (uint64_t(1) << 20);
  return o;
}

// Collects what an algorithm saves, then lays it out as checkpoints always have: every
// network's tensors in the order given, then each optimiser's moments ("<name>.m",
// "<name>.v") and its step count in adamSteps, in the order given, then each vector.
class CheckpointWriter final : public StateWriter {
 public:
  void network(std::string_view name, const nn::Trainable& net) override { networks_.push_back({std::string(name), &net}); }
  void optimizer(std::string_view name, const nn::Adam& adam) override {
    optimizers_.push_back({std::string(name), &adam});
  }
  void vector(std::string_view name, std::span<const float> values) override {
    vectors_.push_back({std::string(name), std::vector<float>(values.begin(), values.end())});
  }
  void rng(const Rng& rng) override {
    std::ostringstream text;
    text << rng;
    rng_ = text.str();
  }
  void updates(uint64_t count) override { updates_ = count; }

  void write(proto::Checkpoint::Builder c) const {
    c.setUpdates(updates_);
    unsigned count = 0;
    for (const auto& [name, net] : networks_) count += nn::tensor_count(*net);
    auto tensors = c.initTensors(count + 2 * unsigned(optimizers_.size()) + unsigned(vectors_.size()));
    unsigned at = 0;
    for (const auto& [name, net] : networks_) {
      nn::write_tensors(*net, name, tensors, at);
      at += nn::tensor_count(*net);
    }
    auto steps = c.initAdamSteps(unsigned(optimizers_.size()));
    for (unsigned i = 0; i < optimizers_.size(); ++i) {
      const auto& [name, adam] = optimizers_[i];
      nn::write_vector(adam->first_moment(), name + ".m", tensors[at++]);
      nn::write_vector(adam->second_moment(), name + ".v", tensors[at++]);
      steps.set(i, uint64_t(adam->step_count()));
    }
    for (const auto& [name, values] : vectors_) nn::write_vector(values, name, tensors[at++]);
    c.setRngState(rng_);
  }

 private:
  std::vector<std::pair<std::string, const nn::Trainable*>> networks_;
  std::vector<std::pair<std::string, const nn::Adam*>> optimizers_;
  std::vector<std::pair<std::string, std::vector<float>>> vectors_;
  std::string rng_;
  uint64_t updates_ = 0;
};

// The inverse: tensors by name, optimisers' step counts in the order they are asked for.
class CheckpointReader final : public StateReader {
 public:
  CheckpointReader(proto::Checkpoint::Reader c, std::string dir) : c_(c), dir_(std::move(dir)) {}

  void network(std::string_view name, nn::Trainable& net) const override { nn::read_tensors(net, std::string(name), c_.getTensors()); }
  void optimizer(std::string_view name, nn::Adam& adam) const override {
    if (next_optimizer_ >= c_.getAdamSteps().size()) throw std::runtime_error(dir_ + ": optimiser count differs");
    std::vector<float> m(size_t(adam.num_params())), v(m.size());
    nn::read_vector(m, std::string(name) + ".m", c_.getTensors());
    nn::read_vector(v, std::string(name) + ".v", c_.getTensors());
    adam.restore(int64_t(c_.getAdamSteps()[next_optimizer_++]), m, v);
  }
  void vector(std::string_view name, std::span<float> values) const override {
    nn::read_vector(values, std::string(name), c_.getTensors());
  }
  void rng(Rng& rng) const override {
    std::istringstream text(c_.getRngState().cStr());
    text >> rng;
  }
  uint64_t updates() const override { return c_.getUpdates(); }

  // Every optimiser of the checkpoint was restored.
  void check_complete() const {
    if (next_optimizer_ != c_.getAdamSteps().size()) throw std::runtime_error(dir_ + ": optimiser count differs");
  }

 private:
  proto::Checkpoint::Reader c_;
  std::string dir_;
  mutable unsigned next_optimizer_ = 0;
};

}  // namespace

void save_checkpoint(const std::string& dir_name, const Algorithm& a, const CheckpointInfo& info) {
  capnp::MallocMessageBuilder message;
  auto c = message.initRoot<proto::Checkpoint>();
  c.setEnvId(info.env_id);
  c.setAlgo(info.algo);
  c.setActionBins(uint32_t(info.action_bins));
  // What the policy network is made of: what load_policy needs to rebuild it.
  const nn::ModelSpec spec = a.policy().spec();
  auto h = c.initHidden(unsigned(spec.hidden.size()));
  for (size_t i = 0; i < spec.hidden.size(); ++i) h.set(unsigned(i), uint32_t(spec.hidden[i]));
  auto layers = c.initPolicyLayers(unsigned(spec.layers.size()));
  for (size_t i = 0; i < spec.layers.size(); ++i) layers.set(unsigned(i), nn::describe(spec.layers[i]));
  c.setEnvSteps(info.env_steps);
  c.setPolicyVersion(info.policy_version);
  CheckpointWriter state;
  a.save(state);
  state.write(c);

  const auto flat = capnp::messageToFlatArray(message);
  const auto bytes = flat.asChars();
  const fs::path dir(dir_name);
  const fs::path tmp = dir.string() + ".tmp";
  fs::remove_all(tmp);
  try {
    fs::create_directories(tmp);
    write_file_atomically((tmp / "state.bin").string(), std::string_view(bytes.begin(), bytes.size()));
    write_file_atomically((tmp / "MANIFEST").string(), manifest_text(std::string_view(bytes.begin(), bytes.size())));
  } catch (...) {
    // A full disk must not also leave a half-made DIR.tmp taking space (the error says why).
    std::error_code ignored;
    fs::remove_all(tmp, ignored);
    throw;
  }
  const fs::path old = dir.string() + ".old";
  fs::remove_all(old);
  if (fs::exists(dir)) fs::rename(dir, old);
  fs::rename(tmp, dir);
  fsync_directory(dir.parent_path().empty() ? "." : dir.parent_path().string());
  fs::remove_all(old);
}

void save_run_checkpoint(const std::string& run_dir, const Algorithm& a, const CheckpointInfo& info, int keep) {
  const fs::path all = fs::path(run_dir) / "checkpoints";
  fs::create_directories(all);
  char name[32];
  std::snprintf(name, sizeof name, "%012llu", static_cast<unsigned long long>(a.updates()));
  // A complete checkpoint at this update count holds this very state (no update since):
  // it stays, rather than being replaced through a moment without it.
  bool have = false;
  try {
    read_verified(all / name);
    have = true;
  } catch (const std::exception&) {
  }
  if (!have) save_checkpoint((all / name).string(), a, info);
  // The link: made beside, then renamed over the old one (rename is atomic).
  const fs::path link = fs::path(run_dir) / "checkpoint", tmp = fs::path(run_dir) / "checkpoint.link";
  fs::remove(tmp);
  fs::create_directory_symlink(fs::path("checkpoints") / name, tmp);
  if (fs::is_directory(fs::symlink_status(link))) fs::remove_all(link);  // a run from before K were kept
  fs::rename(tmp, link);
  fsync_directory(run_dir);
  std::vector<std::string> names;
  for (const auto& e : fs::directory_iterator(all)) names.push_back(e.path().filename().string());
  std::sort(names.begin(), names.end(), std::greater<>());  // newest first (fixed width)
  // Only checkpoints that verify count towards `keep`; what is past them goes (older ones,
  // leftovers of saves that died, corrupt ones).
  int kept = 0;
  for (const auto& n : names) {
    bool complete = n.size() == 12 && n.find_first_not_of("0123456789") == std::string::npos;
    if (complete && n != name && kept < std::max(1, keep)) {
      try {
        read_verified(all / n);
      } catch (const std::exception&) {
        complete = false;
      }
    }
    if (n == name || (complete && kept < std::max(1, keep))) {
      ++kept;
      continue;
    }
    fs::remove_all(all / n);
  }
}

std::string newest_checkpoint(const std::string& run_dir, std::vector<std::string>* skipped) {
  std::vector<fs::path> candidates;
  const fs::path all = fs::path(run_dir) / "checkpoints";
  if (fs::is_directory(all)) {
    for (const auto& e : fs::directory_iterator(all)) {
      const auto n = e.path().filename().string();
      if (n.size() == 12 && n.find_first_not_of("0123456789") == std::string::npos) candidates.push_back(e.path());
    }
  }
  std::sort(candidates.begin(), candidates.end(), std::greater<>());
  // A run from before K were kept has RUN/checkpoint as a directory.
  const fs::path single = fs::path(run_dir) / "checkpoint";
  if (fs::is_directory(single) && !fs::is_symlink(single)) candidates.push_back(single);
  for (const auto& c : candidates) {
    try {
      read_verified(c);
      return c.string();
    } catch (const std::exception& e) {
      // torn or corrupt: the one before, and the caller can say which was passed over
      if (skipped != nullptr) skipped->push_back(e.what());
    }
  }
  return "";
}

bool save_best_checkpoint(const std::string& run_dir, uint64_t updates, double return_mean, uint64_t env_steps) {
  char name[32];
  std::snprintf(name, sizeof name, "%012llu", static_cast<unsigned long long>(updates));
  const fs::path source = fs::path(run_dir) / "checkpoints" / name;
  try {
    read_verified(source);
  } catch (const std::exception&) {
    return false;
  }
  const fs::path best = fs::path(run_dir) / "best", tmp = fs::path(run_dir) / "best.tmp",
                 old = fs::path(run_dir) / "best.old";
  fs::remove_all(tmp);
  try {
    fs::create_directory(tmp);
    fs::create_hard_link(source / "state.bin", tmp / "state.bin");
    fs::create_hard_link(source / "MANIFEST", tmp / "MANIFEST");
    std::ostringstream line;
    line.precision(17);
    line << return_mean << ' ' << env_steps << ' ' << updates << '\n';
    write_file_atomically((tmp / "EVAL").string(), line.str());
  } catch (...) {
    std::error_code ignored;
    fs::remove_all(tmp, ignored);
    throw;
  }
  fs::remove_all(old);
  if (fs::exists(best)) fs::rename(best, old);
  fs::rename(tmp, best);
  fsync_directory(run_dir);
  fs::remove_all(old);
  return true;
}

std::optional<BestCheckpoint> best_checkpoint(const std::string& run_dir) {
  const fs::path best = fs::path(run_dir) / "best";
  if (!fs::exists(best)) return std::nullopt;
  read_verified(best);  // throws naming what is wrong
  BestCheckpoint b;
  b.dir = best.string();
  std::istringstream line(read_file((best / "EVAL").string()));
  if (!(line >> b.return_mean >> b.env_steps >> b.updates) || !std::isfinite(b.return_mean)) {
    throw std::runtime_error((best / "EVAL").string() + ": expected \"return_mean env_steps updates\"");
  }
  return b;
}

CheckpointInfo load_checkpoint(const std::string& dir, Algorithm& a) {
  const auto words = read_verified(dir);
  return bus::decode([&] {  // the reader too: its segment table can be corrupt
    capnp::FlatArrayMessageReader reader(words.asPtr(), checkpoint_reader_options(words.size()));
    auto c = reader.getRoot<proto::Checkpoint>();
    const CheckpointReader state(c, dir);
    a.restore(state);
    state.check_complete();
    return CheckpointInfo{c.getEnvId().cStr(), c.getAlgo().cStr(), c.getEnvSteps(), c.getPolicyVersion(),
                          int(c.getActionBins())};
  });
}

std::unique_ptr<NetworkPolicy> load_policy(const std::string& dir) {
  const auto words = read_verified(dir);
  return bus::decode([&] {
    capnp::FlatArrayMessageReader reader(words.asPtr(), checkpoint_reader_options(words.size()));
    auto c = reader.getRoot<proto::Checkpoint>();
    const EnvSpec env = wrapped_env_spec(c.getEnvId().cStr());  // with the run's wrappers
    nn::ModelSpec spec;
    for (auto h : c.getHidden()) spec.hidden.push_back(int(h));
    try {
      for (auto text : c.getPolicyLayers()) spec.layers.push_back(nn::parse_layer(text.cStr()));
    } catch (const std::invalid_argument& e) {
      throw std::runtime_error(dir + ": its policy layers do not read: " + e.what());
    }
    // The algorithm names the head of its policy network (common/policy_head.h).
    const std::optional<Algo> algo = parse_enum<Algo>(c.getAlgo().cStr());
    if (!algo) throw std::runtime_error(dir + ": unknown algorithm \"" + std::string(c.getAlgo().cStr()) + "\"");
    const PolicyHead head = policy_head(*algo, int(c.getActionBins()));
    std::unique_ptr<NetworkPolicy> policy;
    try {
      policy = std::make_unique<NetworkPolicy>(env.observation, spec, env.action, 1, head);
    } catch (const std::invalid_argument& e) {
      throw std::runtime_error(dir + ": its policy network does not fit " + env.id + ": " + e.what());
    }
    // The policy network's name in the algorithm's state (learner/dqn.h: its Q network).
    nn::read_tensors(policy->network(), head.kind == PolicyHead::Kind::kBranchingQ ? "q" : "actor", c.getTensors());
    return policy;
  });
}

}  // namespace polyak::learner
