// Broken replay disks on resume (issue 16, finding 4). A short durable Pendulum-v1 run (1
// actor, 1 shard) is stopped by SIGKILL of its launcher (the children die with it, so the
// journal holds records after the last snapshot, as after a power cut), its shard
// directory is damaged, and `polyak train --resume` must either refuse naming the damage or
// finish: never hang, never lose acknowledged transitions without saying so.
//   - two bytes overwritten in the middle of a journal segment: refused naming the segment
//     and the offset; with --accept-loss it finishes and the shard's log states the loss;
//   - the MANIFEST deleted: the snapshot is kept and recovered from, every transition the
//     actor saw acknowledged is still stored, and the run finishes.
// Each step has a deadline; the whole test stays under 30 s on a busy 2-core machine.
#include <gtest/gtest.h>
#include <signal.h>
#include <sys/wait.h>

#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <map>
#include <regex>
#include <string>
#include <thread>
#include <tuple>

#include "common/config.h"
#include "common/subprocess.h"
#include "replay/checkpointing/shard_directory.h"
#include "replay/shard_server.h"
#include "tests/support/files.h"
#include "tests/support/run_processes.h"

namespace polyak {
namespace {
namespace fs = std::filesystem;
using namespace std::chrono_literals;
using test::read_csv;
using test::slurp;

struct Finished {
  bool exited = false;  // false: the deadline passed (the launcher was then killed)
  int code = -1;
  std::string out;
};

class RecoveryFaultTest : public ::testing::Test {
 protected:
  RecoveryFaultTest() : run_dir_(dir_.path() / "runs" / "disk"), shard_dir_(run_dir_ / "replay-0") {}

  // `shards` shards and as many actors.
  std::string config(double snapshot_every_s, int shards) const {
    return "[run]\nname = \"disk\"\nenv = \"Pendulum-v1\"\nseed = 16\ntotal_env_steps = " + std::to_string(total_steps_) + "\nruns_dir = \"" +
           (dir_.path() / "runs").string() + "\"\n[topology]\nactors = " + std::to_string(shards) +
           "\nshards = " + std::to_string(shards) + "\n"
           "[actor]\nrandom_steps = 1000\nack_ledger = true\nresend_after_s = 0.5\n"
           "[replay]\ncapacity = 100000\nmin_size = 1000\nsamples_per_insert = 100\nn_step = 3\n"
           "durability = \"fsync\"\nsnapshot_every_s = " +
           std::to_string(snapshot_every_s) +
           "\n[learner]\nhidden = [64, 64]\nbatch_size = 100\ncheckpoint_every = 500\n"
           "[eval]\nevery_env_steps = 3000\nepisodes = 10\n";
  }

  Subprocess launch(std::vector<std::string> args, const std::string& out) const {
    Subprocess::Options o;
    o.argv = {std::string(POLYAK_BIN_DIR) + "/polyak", "train"};
    o.argv.insert(o.argv.end(), args.begin(), args.end());
    o.argv.push_back("--quiet");
    o.log_path = (dir_.path() / out).string();
    return Subprocess(std::move(o));
  }

  // Starts a run, lets the shard take `inserts` transitions (the learner has checkpointed by
  // then), and SIGKILLs the launcher; returns once no process of the run is left.
  void run_then_kill_launcher(double snapshot_every_s, uint64_t inserts, int shards = 1) {
    const fs::path config_path = dir_.path() / "disk.toml";
    std::ofstream(config_path) << config(snapshot_every_s, shards);
    Subprocess launcher = launch({config_path.string()}, "first.out");
    const auto until = std::chrono::steady_clock::now() + 20s;
    while (shard_inserts() < inserts && std::chrono::steady_clock::now() < until && !launcher.poll()) {
      std::this_thread::sleep_for(20ms);
    }
    ASSERT_GE(shard_inserts(), inserts) << slurp(dir_.path() / "first.out");
    ASSERT_TRUE(fs::exists(run_dir_ / "checkpoint")) << "no learner checkpoint to resume from";
    launcher.signal(SIGKILL);
    ASSERT_TRUE(launcher.wait_for(5s));
    const auto deadline = std::chrono::steady_clock::now() + 5s;
    while (!test::run_processes(run_dir_.string()).empty() && std::chrono::steady_clock::now() < deadline) {
      std::this_thread::sleep_for(20ms);
    }
    ASSERT_TRUE(test::run_processes(run_dir_.string()).empty()) << "the run outlived its launcher";
  }

  // `polyak train --resume` (plus `extra`), waited for at most `deadline`.
  Finished resume(const std::vector<std::string>& extra, std::chrono::milliseconds deadline, const std::string& out) {
    std::vector<std::string> args{"--resume", run_dir_.string()};
    args.insert(args.end(), extra.begin(), extra.end());
    Subprocess launcher = launch(args, out);
    Finished f;
    f.exited = launcher.wait_for(deadline);
    if (!f.exited) launcher.stop(2000ms);
    const int status = launcher.wait_status().value_or(-1);
    f.code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
    f.out = slurp(dir_.path() / out);
    return f;
  }

  // The final evaluation's mean return (10 episodes), from the launcher's last line.
  static double final_return(const std::string& out) {
    std::smatch m;
    if (!std::regex_search(out, m, std::regex(R"(final eval return: (-?[0-9.]+) ± [0-9.]+ \(10 episodes\))"))) {
      return -1e9;
    }
    return std::stod(m[1]);
  }

  uint64_t shard_inserts() const {
    const auto rows = read_csv(run_dir_ / "replay-0.csv");
    return rows.size() < 2 || rows.back().size() < 3 ? 0 : std::stoull(rows.back()[2]);
  }

  // The newest journal segment of shard 0 and its size.
  std::pair<fs::path, uint64_t> newest_segment() const {
    const auto listing = replay::list_shard_directory(shard_dir_.string());
    if (listing.segments.empty()) return {};
    const fs::path p = shard_dir_ / replay::segment_name(listing.segments.back());
    return {p, fs::file_size(p)};
  }

  using Key = std::tuple<uint32_t, uint64_t>;  // actor, sequence
  std::map<Key, uint32_t> acknowledged() const {
    std::map<Key, uint32_t> acks;
    const auto rows = read_csv(run_dir_ / "acks-0.csv");
    for (size_t r = 1; r < rows.size(); ++r) {
      if (rows[r][0] == "actor") continue;  // a resumed actor's ledger continues the file
      acks[Key{uint32_t(std::stoul(rows[r][0])), std::stoull(rows[r][2])}] = uint32_t(std::stoul(rows[r][3]));
    }
    return acks;
  }
  // What shard 0 holds, recovered from its directory as a restart would.
  std::map<Key, uint32_t> stored() const {
    const RunConfig config = load_config((run_dir_ / "config.toml").string());
    replay::ShardOptions o;
    o.endpoint = "inproc://inspect";
    o.capacity = config.shard_capacity();
    o.obs_dim = 3;
    o.action_dim = 1;
    o.selector = config.replay.selector;
    o.data_dir = shard_dir_.string();
    o.sync = false;
    zmq::context_t context(0);
    replay::ShardServer server(context, o);
    std::map<Key, uint32_t> items;
    for (int64_t slot = 0; slot < server.table().size(); ++slot) {
      const uint64_t origin = server.table().origin(slot);
      ++items[Key{replay::origin_actor(origin), replay::origin_sequence(origin)}];
    }
    return items;
  }

  // Two bytes in the middle of shard 0's newest journal segment, inverted.
  std::pair<fs::path, uint64_t> corrupt_mid_segment() const {
    const auto [segment, size] = newest_segment();
    EXPECT_GT(size, 100000u) << "the journal holds too little to corrupt its middle";
    const uint64_t at = size / 2 / 8 * 8;  // the first bytes of an 8-byte word: never padding
    std::fstream f(segment, std::ios::in | std::ios::out | std::ios::binary);
    char two[2];
    f.seekg(std::streamoff(at));
    f.read(two, 2);
    two[0] = char(~two[0]);
    two[1] = char(~two[1]);
    f.seekp(std::streamoff(at));
    f.write(two, 2);
    return {segment, size};
  }

  // A resume refuses the corrupt segment naming it; one with --accept-loss finishes the
  // whole budget (what was lost is redone) and learns, and the shard's log states the loss.
  void expect_refused_then_accepted(const fs::path& segment, uint64_t size) {
    const Finished refused = resume({}, 20s, "refused.out");
    std::printf("refused resume:\n%s", refused.out.c_str());
    ASSERT_TRUE(refused.exited) << "the resume of a corrupt journal hung:\n" << refused.out;
    EXPECT_NE(refused.code, 0) << refused.out;
    EXPECT_NE(refused.out.find("corrupt journal"), std::string::npos) << refused.out;
    EXPECT_NE(refused.out.find(segment.filename().string()), std::string::npos) << refused.out;
    EXPECT_NE(refused.out.find("byte offset"), std::string::npos) << refused.out;
    EXPECT_NE(refused.out.find("--accept-loss"), std::string::npos) << refused.out;
    EXPECT_EQ(refused.out.find("restarting it"), std::string::npos) << "a refusal is not a crash:\n" << refused.out;
    EXPECT_EQ(fs::file_size(segment), size) << "a refused recovery cut the journal";

    const Finished accepted = resume({"--accept-loss"}, 30s, "accepted.out");
    ASSERT_TRUE(accepted.exited) << "the resume after an accepted loss hung:\n" << accepted.out;
    EXPECT_EQ(accepted.code, 0) << accepted.out;
    EXPECT_NE(accepted.out.find("final eval return"), std::string::npos) << accepted.out;
    EXPECT_NE(accepted.out.find("after " + std::to_string(total_steps_) + " env steps"), std::string::npos) << accepted.out;
    EXPECT_GE(final_return(accepted.out), -200.0) << accepted.out;  // what was lost was redone
    std::printf("resume with --accept-loss:\n%s", accepted.out.c_str());
    const std::string shard_log = slurp(run_dir_ / "logs" / "replay-0.log");
    EXPECT_NE(shard_log.find("DATA LOST (--accept-loss)"), std::string::npos) << shard_log;
  }

  TempDir dir_;
  fs::path run_dir_, shard_dir_;
  // The run's budget: 8000 steps (tests/support/learning_run.h's); after Pendulum's resets began
  // drawing NumPy's stream, a 6000-step resume after an accepted loss ended once at -230.
  int total_steps_ = 8000;
};

TEST_F(RecoveryFaultTest, MidSegmentCorruptionIsRefusedNamingItThenAcceptedKnowinglyAndTheRunFinishes) {
  run_then_kill_launcher(/*snapshot_every_s=*/600, 3000);  // no snapshot: the journal holds it all
  const auto [segment, size] = corrupt_mid_segment();
  expect_refused_then_accepted(segment, size);
}

// As the issue found it: two shards, one of them damaged. The other shard's actor is done
// with its share; the damaged one's actor redoes what was lost, and the learner counts
// from what the shards hold, so the resume neither hangs (it did at 5944 of 6000 steps)
// nor stops short.
TEST_F(RecoveryFaultTest, MidSegmentCorruptionOfOneOfTwoShardsIsAcceptedKnowinglyAndTheRunFinishes) {
  total_steps_ = 10000;  // two actors: 6000 steps of uniform replay end near -450 as often as near -150
  run_then_kill_launcher(/*snapshot_every_s=*/600, 1500, /*shards=*/2);
  const auto [segment, size] = corrupt_mid_segment();
  expect_refused_then_accepted(segment, size);
}

TEST_F(RecoveryFaultTest, ADeletedManifestKeepsTheSnapshotLosesNothingAcknowledgedAndTheRunFinishes) {
  run_then_kill_launcher(/*snapshot_every_s=*/0.5, 3000);
  ASSERT_TRUE(fs::remove(shard_dir_ / "MANIFEST")) << "no snapshot was completed before the kill";
  const auto listing = replay::list_shard_directory(shard_dir_.string());
  ASSERT_FALSE(listing.snapshots.empty());
  const std::string snapshot = replay::snapshot_name(listing.snapshots.back());

  const Finished done = resume({}, 25s, "resumed.out");
  std::printf("resume without a MANIFEST:\n%s", done.out.c_str());
  ASSERT_TRUE(done.exited) << "the resume without a MANIFEST hung:\n" << done.out;
  EXPECT_EQ(done.code, 0) << done.out;
  EXPECT_NE(done.out.find("after " + std::to_string(total_steps_) + " env steps"), std::string::npos) << done.out;
  EXPECT_GE(final_return(done.out), -200.0) << done.out;
  const std::string shard_log = slurp(run_dir_ / "logs" / "replay-0.log");
  // Reported by name (with any other snapshot file, all kept) and recovered from.
  const size_t reported = shard_log.find("has no MANIFEST but snapshot files ");
  ASSERT_NE(reported, std::string::npos) << shard_log;
  const std::string line = shard_log.substr(reported, shard_log.find('\n', reported) - reported);
  EXPECT_NE(line.find(snapshot), std::string::npos) << line;
  EXPECT_NE(line.find("(all kept, none deleted)"), std::string::npos) << line;
  // Every batch the actor saw acknowledged, before the kill and after, is stored.
  const auto acks = acknowledged();
  const auto items = stored();
  ASSERT_GT(acks.size(), 10u);
  for (const auto& [key, count] : acks) {
    const auto it = items.find(key);
    ASSERT_NE(it, items.end()) << "batch " << std::get<1>(key) << " was acknowledged but is not stored";
    EXPECT_EQ(it->second, count) << "batch " << std::get<1>(key);
  }
  uint64_t total = 0;
  for (const auto& [key, count] : items) total += count;
  EXPECT_EQ(total, uint64_t(total_steps_));  // the whole budget, once
}

}  // namespace
}  // namespace polyak
