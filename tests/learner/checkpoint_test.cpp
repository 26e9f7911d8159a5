// Learner checkpoints: the whole state comes back (training continues bit for bit), a run
// keeps its last K behind an atomically replaced link, and a torn or corrupt newest
// checkpoint falls back to the one before.
#include "learner/checkpoint.h"
#include "learner/td3.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <signal.h>
#include <sys/resource.h>

#include <cerrno>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <vector>

#include "tests/learner/random_batch.h"
#include "tests/support/files.h"

namespace polyak::learner {
namespace {
namespace fs = std::filesystem;
using ::testing::HasSubstr;

Td3Options options(uint64_t seed) {
  Td3Options o;
  o.obs_dim = 3;  // Pendulum-v1's, so that load_policy can rebuild the policy
  o.action_dim = 1;
  o.hidden = {16, 16};
  o.batch_size = 8;
  o.seed = seed;
  return o;
}

std::vector<float> all_params(Td3& a) {
  std::vector<float> out;
  auto add = [&](nn::Trainable& net) { out.insert(out.end(), net.params().begin(), net.params().end()); };
  add(a.actor());
  add(a.actor_target());
  for (int i = 0; i < a.options().num_critics; ++i) {
    add(a.critic(i));
    add(a.critic_target(i));
  }
  return out;
}

class CheckpointTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() / ("polyak-ckpt-" + std::to_string(getpid()));
    fs::remove_all(dir_);
    fs::create_directories(dir_);
  }
  void TearDown() override { fs::remove_all(dir_); }
  std::string run_dir() const { return (dir_ / "run").string(); }
  fs::path dir_;
};

TEST_F(CheckpointTest, RestoresEveryNetworkOptimiserCounterAndRngSoTrainingContinuesIdentically) {
  Td3 a(options(1));
  for (int i = 0; i < 5; ++i) a.update(random_batch(a.options(), uint64_t(i)));
  save_checkpoint((dir_ / "c").string(), a, {"Pendulum-v1", "td3", 1234, 17});

  Td3 b(options(99));  // other initial weights and RNG state
  ASSERT_NE(all_params(a), all_params(b));
  const auto info = load_checkpoint((dir_ / "c").string(), b);
  EXPECT_EQ(info.env_id, "Pendulum-v1");
  EXPECT_EQ(info.algo, "td3");
  EXPECT_EQ(info.env_steps, 1234u);
  EXPECT_EQ(info.policy_version, 17u);
  EXPECT_EQ(b.updates(), a.updates());
  EXPECT_EQ(all_params(b), all_params(a));
  // Adam's moments and step counts, the delay phase and the smoothing noise's RNG: the next
  // updates (critic and actor) agree bit for bit only if all of them came back.
  for (int i = 5; i < 9; ++i) {
    const auto batch = random_batch(a.options(), uint64_t(i));
    const auto sa = a.update(batch), sb = b.update(batch);
    EXPECT_EQ(sa.critic_loss, sb.critic_loss) << "update " << i;
    EXPECT_EQ(sa.actor_updated, sb.actor_updated) << "update " << i;
  }
  EXPECT_EQ(all_params(b), all_params(a));
}

TEST_F(CheckpointTest, RefusesAnotherArchitectureNamingIt) {
  Td3 a(options(1));
  save_checkpoint((dir_ / "c").string(), a, {"Pendulum-v1", "td3", 0, 0});
  auto other = options(1);
  other.hidden = {32, 16};
  Td3 b(other);
  try {
    load_checkpoint((dir_ / "c").string(), b);
    FAIL() << "loaded a 16-16 checkpoint into a 32-16 learner";
  } catch (const std::exception& e) {
    EXPECT_THAT(e.what(), HasSubstr("actor"));
  }
}

TEST_F(CheckpointTest, AFlippedByteInTheStateIsCaughtByTheManifestsCrc) {
  Td3 a(options(1));
  const std::string dir = (dir_ / "c").string();
  save_checkpoint(dir, a, {"Pendulum-v1", "td3", 0, 0});
  EXPECT_THAT(test::slurp(dir + "/MANIFEST"), ::testing::MatchesRegex("state\\.bin [0-9]+ crc32c:[0-9a-f]{8}\n"));
  std::string state = test::slurp(dir + "/state.bin");
  state[state.size() / 2] ^= 0x10;
  std::ofstream(dir + "/state.bin", std::ios::binary) << state;
  Td3 b(options(2));
  try {
    load_checkpoint(dir, b);
    FAIL() << "loaded a corrupt state";
  } catch (const std::runtime_error& e) {
    EXPECT_THAT(e.what(), HasSubstr("is corrupt (size or CRC-32C differs from MANIFEST"));
  }
}

TEST_F(CheckpointTest, AManifestOfAnOlderPolyakIsRefusedSayingSo) {
  Td3 a(options(1));
  const std::string dir = (dir_ / "c").string();
  save_checkpoint(dir, a, {"Pendulum-v1", "td3", 0, 0});
  const auto size = fs::file_size(dir + "/state.bin");
  std::ofstream(dir + "/MANIFEST") << "state.bin " << size << " 8f3a6c0d12e4b5a7\n";  // FNV-1a era
  Td3 b(options(2));
  try {
    load_checkpoint(dir, b);
    FAIL() << "loaded a checkpoint whose manifest this version cannot check";
  } catch (const std::runtime_error& e) {
    EXPECT_THAT(e.what(), HasSubstr("written by an older Polyak"));
  }
}

TEST_F(CheckpointTest, ARunKeepsItsLastKAndLinksTheNewest) {
  Td3 a(options(1));
  for (int i = 0; i < 5; ++i) {
    a.update(random_batch(a.options(), uint64_t(i)));
    save_run_checkpoint(run_dir(), a, {"Pendulum-v1", "td3", uint64_t(100 * i), uint64_t(i)}, 3);
  }
  std::vector<std::string> kept;
  for (const auto& e : fs::directory_iterator(fs::path(run_dir()) / "checkpoints")) kept.push_back(e.path().filename().string());
  std::sort(kept.begin(), kept.end());
  EXPECT_EQ(kept, (std::vector<std::string>{"000000000003", "000000000004", "000000000005"}));
  const fs::path link = fs::path(run_dir()) / "checkpoint";
  ASSERT_TRUE(fs::is_symlink(link));
  EXPECT_EQ(fs::read_symlink(link), fs::path("checkpoints") / "000000000005");  // relative: the run can move
  EXPECT_EQ(newest_checkpoint(run_dir()), (fs::path(run_dir()) / "checkpoints" / "000000000005").string());
  Td3 b(options(2));
  EXPECT_EQ(load_checkpoint(link.string(), b).env_steps, 400u);  // through the link
  EXPECT_EQ(b.updates(), 5u);
  EXPECT_TRUE(load_policy(link.string()) != nullptr);
  // Saving again at the same update count (no update since: the same state) keeps the
  // complete one there instead of replacing it through a moment without it.
  save_run_checkpoint(run_dir(), a, {"Pendulum-v1", "td3", 999, 5}, 3);
  EXPECT_EQ(load_checkpoint(link.string(), b).env_steps, 400u);
}

TEST_F(CheckpointTest, TheBestCheckpointOutlivesTheRotationAndOnlyAStoredOneCanBecomeIt) {
  Td3 a(options(1));
  a.update(random_batch(a.options(), 0));
  save_run_checkpoint(run_dir(), a, {"Pendulum-v1", "td3", 100, 1}, 1);
  const std::vector<float> at_best = all_params(a);
  EXPECT_FALSE(best_checkpoint(run_dir()).has_value());
  ASSERT_TRUE(save_best_checkpoint(run_dir(), 1, -150.25, 100));
  // Two more checkpoints with K = 1: checkpoints/000000000001 is rotated out, RUN/best stays.
  for (int i = 1; i < 3; ++i) {
    a.update(random_batch(a.options(), uint64_t(i)));
    save_run_checkpoint(run_dir(), a, {"Pendulum-v1", "td3", uint64_t(100 * (i + 1)), uint64_t(i + 1)}, 1);
  }
  EXPECT_FALSE(fs::exists(fs::path(run_dir()) / "checkpoints" / "000000000001"));
  const auto best = best_checkpoint(run_dir());
  ASSERT_TRUE(best.has_value());
  EXPECT_EQ(best->dir, (fs::path(run_dir()) / "best").string());
  EXPECT_EQ(best->return_mean, -150.25);
  EXPECT_EQ(best->env_steps, 100u);
  EXPECT_EQ(best->updates, 1u);
  Td3 b(options(2));
  EXPECT_EQ(load_checkpoint(best->dir, b).env_steps, 100u);
  EXPECT_EQ(all_params(b), at_best);
  // A checkpoint that is gone cannot become the best: nothing changes.
  EXPECT_FALSE(save_best_checkpoint(run_dir(), 1, -100.0, 100));
  EXPECT_EQ(best_checkpoint(run_dir())->return_mean, -150.25);
  // A newer one replaces it whole.
  ASSERT_TRUE(save_best_checkpoint(run_dir(), 3, -120.5, 300));
  EXPECT_EQ(best_checkpoint(run_dir())->updates, 3u);
  EXPECT_EQ(load_checkpoint(best->dir, b).env_steps, 300u);
  EXPECT_FALSE(fs::exists(fs::path(run_dir()) / "best.tmp"));
  EXPECT_FALSE(fs::exists(fs::path(run_dir()) / "best.old"));
  // A damaged EVAL line is named, not guessed at.
  std::ofstream(fs::path(run_dir()) / "best" / "EVAL") << "nan 300 3\n";
  try {
    best_checkpoint(run_dir());
    ADD_FAILURE() << "a non-finite best return was accepted";
  } catch (const std::runtime_error& e) {
    EXPECT_THAT(e.what(), HasSubstr("best/EVAL"));
  }
}

TEST_F(CheckpointTest, OnlyCheckpointsThatVerifyCountTowardsTheKKept) {
  Td3 a(options(1));
  for (int i = 0; i < 3; ++i) {
    a.update(random_batch(a.options(), uint64_t(i)));
    save_run_checkpoint(run_dir(), a, {"Pendulum-v1", "td3", uint64_t(i), uint64_t(i)}, 2);
  }
  const fs::path all = fs::path(run_dir()) / "checkpoints";
  fs::remove(all / "000000000003" / "MANIFEST");  // torn
  a.update(random_batch(a.options(), 9));
  save_run_checkpoint(run_dir(), a, {"Pendulum-v1", "td3", 9, 9}, 2);
  std::vector<std::string> kept;
  for (const auto& e : fs::directory_iterator(all)) kept.push_back(e.path().filename().string());
  std::sort(kept.begin(), kept.end());
  EXPECT_EQ(kept, (std::vector<std::string>{"000000000002", "000000000004"}));  // the torn one went
}

TEST_F(CheckpointTest, ATornOrCorruptNewestCheckpointFallsBackToTheOneBefore) {
  Td3 a(options(1));
  for (int i = 0; i < 3; ++i) {
    a.update(random_batch(a.options(), uint64_t(i)));
    save_run_checkpoint(run_dir(), a, {"Pendulum-v1", "td3", uint64_t(i), uint64_t(i)}, 3);
  }
  const fs::path all = fs::path(run_dir()) / "checkpoints";
  {  // one flipped byte in the newest state
    std::fstream f(all / "000000000003" / "state.bin", std::ios::in | std::ios::out | std::ios::binary);
    f.seekp(40);
    char c = 0;
    f.seekg(40);
    f.get(c);
    f.seekp(40);
    f.put(char(c ^ 0x20));
  }
  EXPECT_EQ(newest_checkpoint(run_dir()), (all / "000000000002").string());
  fs::remove(all / "000000000002" / "MANIFEST");  // a save that died before its manifest
  EXPECT_EQ(newest_checkpoint(run_dir()), (all / "000000000001").string());
  fs::remove_all(all / "000000000001");
  EXPECT_EQ(newest_checkpoint(run_dir()), "");
  EXPECT_EQ(newest_checkpoint((dir_ / "nowhere").string()), "");
}

TEST_F(CheckpointTest, AFallBackPastACorruptNewestCheckpointNamesItAndWhy) {
  Td3 a(options(1));
  for (int i = 0; i < 2; ++i) {
    a.update(random_batch(a.options(), uint64_t(i)));
    save_run_checkpoint(run_dir(), a, {"Pendulum-v1", "td3", uint64_t(i), uint64_t(i)}, 3);
  }
  const fs::path all = fs::path(run_dir()) / "checkpoints";
  std::vector<std::string> skipped;
  EXPECT_EQ(newest_checkpoint(run_dir(), &skipped), (all / "000000000002").string());
  EXPECT_TRUE(skipped.empty());  // nothing passed over
  fs::resize_file(all / "000000000002" / "state.bin", 16);  // torn: shorter than its MANIFEST says
  EXPECT_EQ(newest_checkpoint(run_dir(), &skipped), (all / "000000000001").string());
  ASSERT_EQ(skipped.size(), 1u);
  EXPECT_THAT(skipped[0], HasSubstr((all / "000000000002" / "state.bin").string()));  // which one
  EXPECT_THAT(skipped[0], HasSubstr("corrupt"));                                      // and why
}

// A disk that fills up in the middle of a checkpoint (here: a file size limit, which fails
// the write with EFBIG even for root, who ignores permissions): the error carries the
// system's reason, and no half-written DIR.tmp is left taking space.
TEST_F(CheckpointTest, AWriteThatFailsNamesTheErrnoAndLeavesNoTemporaryCheckpoint) {
  Td3 a(options(1));
  const std::string dir = (dir_ / "ckpt").string();
  rlimit old{};
  ASSERT_EQ(getrlimit(RLIMIT_FSIZE, &old), 0);
  const auto old_handler = signal(SIGXFSZ, SIG_IGN);  // the write fails with EFBIG instead
  rlimit small = old;
  small.rlim_cur = 4096;  // the state of a 16-16 TD3 is several times that
  ASSERT_EQ(setrlimit(RLIMIT_FSIZE, &small), 0);
  std::string error;
  try {
    save_checkpoint(dir, a, {"Pendulum-v1", "td3", 0, 0});
  } catch (const std::exception& e) {
    error = e.what();
  }
  setrlimit(RLIMIT_FSIZE, &old);
  signal(SIGXFSZ, old_handler);
  EXPECT_THAT(error, HasSubstr("state.bin"));
  EXPECT_THAT(error, HasSubstr(std::strerror(EFBIG)));
  EXPECT_FALSE(fs::exists(dir + ".tmp"));
  EXPECT_FALSE(fs::exists(dir));
}

TEST_F(CheckpointTest, AnOlderRunsSingleCheckpointDirectoryIsStillFound) {
  Td3 a(options(1));
  save_checkpoint(run_dir() + "/checkpoint", a, {"Pendulum-v1", "td3", 7, 1});
  EXPECT_EQ(newest_checkpoint(run_dir()), run_dir() + "/checkpoint");
  a.update(random_batch(a.options(), 1));
  save_run_checkpoint(run_dir(), a, {"Pendulum-v1", "td3", 8, 2}, 2);  // the directory becomes the link
  EXPECT_TRUE(fs::is_symlink(fs::path(run_dir()) / "checkpoint"));
  EXPECT_EQ(newest_checkpoint(run_dir()), (fs::path(run_dir()) / "checkpoints" / "000000000001").string());
}

}  // namespace
}  // namespace polyak::learner
