#include "learner/checkpoint.h"

#include <capnp/serialize.h>
#include <fcntl.h>
#include <unistd.h>

#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <functional>
#include <fstream>
#include <sstream>
#include <cstring>
#include <vector>

#include "actor/envs/registry.h"
#include "common/bus.h"
#include "common/nn/tensor_io.h"
#include "polyak/proto/checkpoint.capnp.h"

namespace polyak::learner {
namespace fs = std::filesystem;
namespace {

uint64_t fnv1a64(const void* data, size_t n) {
  // FNV-1a, 64-bit (Fowler, Noll, Vo): offset basis and prime from the specification.
  uint64_t h = 0xcbf29ce484222325ULL;
  const auto* p = static_cast<const unsigned char*>(data);
  for (size_t i = 0; i < n; ++i) h = (h ^ p[i]) * 0x100000001b3ULL;
  return h;
}

void write_file_synced(const fs::path& path, const void* data, size_t n) {
  const int fd = ::open(path.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
  if (fd < 0) throw std::runtime_error("cannot create " + path.string());
  const char* p = static_cast<const char*>(data);
  size_t left = n;
  while (left > 0) {
    const ssize_t w = ::write(fd, p, left);
    if (w <= 0) {
      ::close(fd);
      throw std::runtime_error("cannot write " + path.string());
    }
    p += w;
    left -= size_t(w);
  }
  if (::fsync(fd) != 0 || ::close(fd) != 0) throw std::runtime_error("cannot sync " + path.string());
}

void sync_dir(const fs::path& dir) {
  const int fd = ::open(dir.c_str(), O_RDONLY | O_DIRECTORY);
  if (fd >= 0) {
    ::fsync(fd);
    ::close(fd);
  }
}

std::vector<char> read_all(const fs::path& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw std::runtime_error("cannot read " + path.string());
  return std::vector<char>(std::istreambuf_iterator<char>(in), {});
}

// Names of the tensors of each network of the algorithm.
struct Named {
  std::string prefix;
  nn::Mlp* net;
};
std::vector<Named> networks(Td3& a) {
  std::vector<Named> out{{"actor", &a.actor()}, {"actor_target", &a.actor_target()}};
  for (int i = 0; i < a.options().num_critics; ++i) {
    out.push_back({"critic" + std::to_string(i), &a.critic(i)});
    out.push_back({"critic_target" + std::to_string(i), &a.critic_target(i)});
  }
  return out;
}
std::vector<std::pair<std::string, nn::Adam*>> optimizers(Td3& a) {
  std::vector<std::pair<std::string, nn::Adam*>> out{{"adam_actor", &a.actor_optimizer()}};
  for (int i = 0; i < a.options().num_critics; ++i) out.push_back({"adam_critic" + std::to_string(i), &a.critic_optimizer(i)});
  return out;
}

// Reads and verifies DIR/state.bin against DIR/MANIFEST.
kj::Array<capnp::word> read_verified(const fs::path& dir) {
  const fs::path manifest = dir / "MANIFEST";
  if (!fs::exists(manifest)) throw std::runtime_error(dir.string() + " is not a complete checkpoint (no MANIFEST)");
  std::ifstream m(manifest);
  std::string name;
  size_t size = 0;
  std::string hash;
  m >> name >> size >> hash;
  if (name != "state.bin") throw std::runtime_error(manifest.string() + ": unexpected content");
  const auto bytes = read_all(dir / "state.bin");
  std::ostringstream h;
  h << std::hex << fnv1a64(bytes.data(), bytes.size());
  if (bytes.size() != size || h.str() != hash) {
    throw std::runtime_error((dir / "state.bin").string() + " is corrupt (size or hash differs from MANIFEST)");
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

}  // namespace

void save_checkpoint(const std::string& dir_name, Td3& a, const CheckpointInfo& info) {
  capnp::MallocMessageBuilder message;
  auto c = message.initRoot<proto::Checkpoint>();
  c.setEnvId(info.env_id);
  c.setAlgo(info.algo);
  const auto& hidden = a.options().hidden;
  auto h = c.initHidden(unsigned(hidden.size()));
  for (size_t i = 0; i < hidden.size(); ++i) h.set(unsigned(i), uint32_t(hidden[i]));
  c.setUpdates(a.updates());
  c.setEnvSteps(info.env_steps);
  c.setPolicyVersion(info.policy_version);
  const auto nets = networks(a);
  const auto opts = optimizers(a);
  unsigned count = 0;
  for (const auto& n : nets) count += nn::tensor_count(*n.net);
  auto tensors = c.initTensors(count + 2 * unsigned(opts.size()));
  unsigned at = 0;
  for (const auto& n : nets) {
    nn::write_tensors(*n.net, n.prefix, tensors, at);
    at += nn::tensor_count(*n.net);
  }
  auto steps = c.initAdamSteps(unsigned(opts.size()));
  for (size_t i = 0; i < opts.size(); ++i) {
    nn::write_vector(opts[i].second->first_moment(), opts[i].first + ".m", tensors[at++]);
    nn::write_vector(opts[i].second->second_moment(), opts[i].first + ".v", tensors[at++]);
    steps.set(unsigned(i), uint64_t(opts[i].second->step_count()));
  }
  std::ostringstream rng;
  rng << a.rng();
  c.setRngState(rng.str());

  const auto flat = capnp::messageToFlatArray(message);
  const auto bytes = flat.asBytes();
  const fs::path dir(dir_name);
  const fs::path tmp = dir.string() + ".tmp";
  fs::remove_all(tmp);
  fs::create_directories(tmp);
  write_file_synced(tmp / "state.bin", bytes.begin(), bytes.size());
  std::ostringstream manifest;
  manifest << "state.bin " << bytes.size() << ' ' << std::hex << fnv1a64(bytes.begin(), bytes.size()) << '\n';
  const std::string m = manifest.str();
  write_file_synced(tmp / "MANIFEST", m.data(), m.size());
  sync_dir(tmp);
  const fs::path old = dir.string() + ".old";
  fs::remove_all(old);
  if (fs::exists(dir)) fs::rename(dir, old);
  fs::rename(tmp, dir);
  sync_dir(dir.parent_path().empty() ? fs::path(".") : dir.parent_path());
  fs::remove_all(old);
}

void save_run_checkpoint(const std::string& run_dir, Td3& a, const CheckpointInfo& info, int keep) {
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
  sync_dir(run_dir);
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

std::string newest_checkpoint(const std::string& run_dir) {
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
    } catch (const std::exception&) {
      // torn or corrupt: the one before
    }
  }
  return "";
}

CheckpointInfo load_checkpoint(const std::string& dir, Td3& a) {
  const auto words = read_verified(dir);
  return bus::decode([&] {  // the reader too: its segment table can be corrupt
    capnp::FlatArrayMessageReader reader(words.asPtr(), checkpoint_reader_options(words.size()));
    auto c = reader.getRoot<proto::Checkpoint>();
    const auto tensors = c.getTensors();
    for (const auto& n : networks(a)) nn::read_tensors(*n.net, n.prefix, tensors);
    const auto opts = optimizers(a);
    if (c.getAdamSteps().size() != opts.size()) throw std::runtime_error(dir + ": optimiser count differs");
    for (size_t i = 0; i < opts.size(); ++i) {
      std::vector<float> m(size_t(opts[i].second->num_params())), v(m.size());
      nn::read_vector(m, opts[i].first + ".m", tensors);
      nn::read_vector(v, opts[i].first + ".v", tensors);
      opts[i].second->restore(int64_t(c.getAdamSteps()[unsigned(i)]), m, v);
    }
    std::istringstream rng(c.getRngState().cStr());
    rng >> a.rng();
    a.set_updates(c.getUpdates());
    return CheckpointInfo{c.getEnvId().cStr(), c.getAlgo().cStr(), c.getEnvSteps(), c.getPolicyVersion()};
  });
}

std::unique_ptr<NetworkPolicy> load_policy(const std::string& dir) {
  const auto words = read_verified(dir);
  return bus::decode([&] {
    capnp::FlatArrayMessageReader reader(words.asPtr(), checkpoint_reader_options(words.size()));
    auto c = reader.getRoot<proto::Checkpoint>();
    const auto env = make_env(c.getEnvId().cStr());
    std::vector<int> hidden;
    for (auto h : c.getHidden()) hidden.push_back(int(h));
    auto policy = std::make_unique<NetworkPolicy>(env->observation_space().size(), hidden, env->action_space());
    nn::read_tensors(policy->network(), "actor", c.getTensors());
    return policy;
  });
}

}  // namespace polyak::learner
