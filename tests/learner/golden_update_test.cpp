// Golden update sequences: TD3 and DDPG, run for a fixed number of updates on fixed batches,
// must leave bit for bit the parameters, optimiser moments, TD errors, losses and checkpoint
// bytes that the code gave when the values were recorded (tests/data/golden_updates.txt,
// recorded with the learner as it was before it was split into roles: the first commit of
// this file, `git log --diff-filter=A -- tests/learner/golden_update_test.cpp`). A
// refactoring that changes one float of one update, or one byte of a checkpoint, fails here.
// Only the checkpoint lines were re-recorded since, twice, when the checkpoint format gained
// a field (Checkpoint.actionBins @9, for DQN's head; Checkpoint.policyLayers @10, for
// networks of layers): every other line held, bit for bit.
//
// The floats depend on the machine as well as the code: the AVX-512 build runs gemm.cpp's
// own kernel where other builds run Eigen's, and Eigen's cache blocking follows the CPU's
// cache sizes. So each recorded line carries the fingerprint of the build and machine that
// made it, and a machine with no line of its own skips, saying so. To record one for a new
// machine: check out that first commit in a worktree, build this test there, run
//   POLYAK_GOLDEN_RECORD=1 build/release/tests/learner_golden_update_test
// and append the lines it prints to tests/data/golden_updates.txt.
#include <gtest/gtest.h>

#include <cstdlib>
#include <fstream>
#include <iostream>
#include <sstream>
#include <string>
#include <vector>

#include "common/crc32c.h"
#include "common/rng.h"
#include "common/atomic_file.h"
#include "learner/checkpoint.h"
#include "learner/td3.h"
#include "tests/learner/random_batch.h"
#include "tests/support/files.h"

namespace polyak::learner {
namespace {

std::string fingerprint() {
#if defined(__AVX512F__)
  std::string isa = "avx512";
#elif defined(__AVX2__) && defined(__FMA__)
  std::string isa = "avx2fma";
#else
  std::string isa = "generic";
#endif
  return isa + "/l1=" + std::to_string(Eigen::l1CacheSize()) + "/l2=" + std::to_string(Eigen::l2CacheSize()) +
         "/l3=" + std::to_string(Eigen::l3CacheSize());
}

template <typename T>
std::string hash_of(std::span<const T> values) {
  std::ostringstream s;
  s << std::hex << crc32c(0, values.data(), values.size_bytes());
  return s.str();
}

struct Scenario {
  std::string name;
  int obs_dim, action_dim, batch_size, updates;
  std::vector<int> hidden;
};

// The batches: random_batch's values, with every fifth transition terminal (discount 0) and
// importance weights in [0.5, 1.5], so the weighted and the non-bootstrapping paths count.
replay::Batch golden_batch(const Td3Options& o, uint64_t seed) {
  auto b = random_batch(o, seed);
  Rng rng(seed ^ 0x5eedULL);
  for (int j = 0; j < o.batch_size; ++j) {
    if (j % 5 == 0) b.discounts[j] = 0.0f;
    b.weights[j] = float(rng.uniform(0.5, 1.5));
  }
  return b;
}

// "<scenario> <algo> <what> <crc32c>" for everything the update sequence leaves.
std::vector<std::string> run_sequence(const Scenario& s, bool ddpg) {
  Td3Options o;
  o.obs_dim = s.obs_dim;
  o.action_dim = s.action_dim;
  o.hidden = s.hidden;
  o.batch_size = s.batch_size;
  o.seed = 20261217;
  o.final_layer_bound = 3e-3;  // the recordings' initialisation (Lillicrap et al.'s, then every run's)
  if (ddpg) o = ddpg_options(o);
  Td3 algorithm(o);
  std::vector<float> losses;
  for (int i = 0; i < s.updates; ++i) {
    const auto stats = algorithm.update(golden_batch(o, 1000 + uint64_t(i)));
    losses.push_back(float(stats.critic_loss));
    losses.push_back(float(stats.actor_loss));
    losses.push_back(float(stats.q_mean));
  }
  const std::string head = s.name + " " + (ddpg ? "ddpg" : "td3") + " ";
  std::vector<std::string> lines;
  auto add = [&](const std::string& what, auto span) { lines.push_back(head + what + " " + hash_of(span)); };
  add("actor", std::span<const float>(algorithm.actor().params()));
  add("actor_target", std::span<const float>(algorithm.actor_target().params()));
  add("actor_adam_m", algorithm.actor_optimizer().first_moment());
  add("actor_adam_v", algorithm.actor_optimizer().second_moment());
  for (int c = 0; c < o.num_critics; ++c) {
    const std::string n = std::to_string(c);
    add("critic" + n, std::span<const float>(algorithm.critic(c).params()));
    add("critic_target" + n, std::span<const float>(algorithm.critic_target(c).params()));
    add("critic_adam_m" + n, algorithm.critic_optimizer(c).first_moment());
    add("critic_adam_v" + n, algorithm.critic_optimizer(c).second_moment());
  }
  const auto& td = algorithm.td_errors();
  add("td_errors", std::span<const float>(td.data(), size_t(td.size())));
  add("losses", std::span<const float>(losses));
  // The checkpoint of that state, byte for byte (its format must not change either).
  const TempDir dir;
  const std::string checkpoint = (dir.path() / "checkpoint").string();
  save_checkpoint(checkpoint, algorithm, {"Golden-v0", ddpg ? "ddpg" : "td3", 12345, 67});
  const std::string bytes = read_file(checkpoint + "/state.bin");
  add("checkpoint", std::span<const char>(bytes.data(), bytes.size()));
  return lines;
}

const std::vector<Scenario>& scenarios() {
  static const std::vector<Scenario> all = {
      {"small", 17, 4, 32, 25, {64, 48}},        // odd sizes: every edge of the kernels
      {"pendulum", 3, 1, 256, 8, {400, 300}},  // the default task's shapes
  };
  return all;
}

TEST(GoldenUpdateTest, Td3AndDdpgSequencesGiveTheRecordedParametersBitForBit) {
  const std::string fp = fingerprint();
  std::vector<std::string> now;
  for (const auto& s : scenarios()) {
    for (bool ddpg : {false, true}) {
      for (auto& line : run_sequence(s, ddpg)) now.push_back(line);
    }
  }
  if (std::getenv("POLYAK_GOLDEN_RECORD")) {
    for (const auto& line : now) std::cout << fp << ' ' << line << '\n';
    return;
  }
  std::ifstream in(std::string(POLYAK_TEST_DATA_DIR) + "/golden_updates.txt");
  ASSERT_TRUE(in) << "tests/data/golden_updates.txt is missing";
  std::vector<std::string> recorded;
  for (std::string line; std::getline(in, line);) {
    if (line.rfind(fp + ' ', 0) == 0) recorded.push_back(line.substr(fp.size() + 1));
  }
  if (recorded.empty()) {
    GTEST_SKIP() << "no golden values recorded for this build and machine (" << fp
                 << "); see the comment at the top of this file to record them";
  }
  ASSERT_EQ(recorded.size(), now.size()) << "the recorded set for " << fp << " has another shape";
  for (size_t i = 0; i < now.size(); ++i) EXPECT_EQ(now[i], recorded[i]) << "on " << fp;
}

// The fingerprint's premise: the same sequence twice in one process gives the same bits
// (nothing in an update depends on time, threads or uninitialised memory).
TEST(GoldenUpdateTest, ASequenceIsRepeatableWithinOneProcess) {
  const auto& s = scenarios()[0];
  EXPECT_EQ(run_sequence(s, false), run_sequence(s, false));
  EXPECT_EQ(run_sequence(s, true), run_sequence(s, true));
}

}  // namespace
}  // namespace polyak::learner
