// A hostile neighbour on the same host (issue 16, finding 1): during a real `polyak train`
// run, a process that does not hold the run's secret sends every shard a hello for actor 0
// as a new process, then an insert, once with no security at all and once with a wrong
// secret. Before the run secret one such 48-byte hello ended the run: actor 0's next insert
// was refused, it exited 1 and the launcher stopped everything. Now the strangers get no
// answer at all (not even the welcome's stream position), are counted in each shard's log,
// and the run finishes on its own with every acknowledged batch in its ledger, in order.
#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <sys/wait.h>

#include <chrono>
#include <cstdio>
#include <fstream>
#include <map>
#include <regex>
#include <string>
#include <thread>

#include "common/bus.h"
#include "common/security.h"
#include "common/subprocess.h"
#include "tests/replay/request_frames.h"
#include "tests/support/files.h"
#include "tests/support/learning_run.h"
#include "tests/support/run_processes.h"

namespace polyak {
namespace {
namespace fs = std::filesystem;
using namespace std::chrono_literals;
using test::read_csv;
using test::slurp;

// 2 actors, 2 shards over the default transport (ipc in the run's private directory),
// 12000 steps of the learning config (tests/support/learning_run.h): long enough to learn
// and to outlast the strangers, with every acknowledgement in a ledger.
void write_config(const fs::path& path, const fs::path& runs) {
  auto run = test::learning_pendulum("neighbours", runs, 12000);
  run["actor"]["send_batch"] = "8";
  run["actor"]["ack_ledger"] = "true";
  run.write(path);
}

// Sends a hello for actor 0 (a new incarnation) and an insert for its stream to `endpoint`
// with `security`; true if anything at all came back within 0.3 s.
bool hijack_answered(zmq::context_t& context, const std::string& endpoint, const bus::Security& security) {
  zmq::socket_t dealer(context, zmq::socket_type::dealer);
  bus::configure_socket(dealer);
  bus::connect(dealer, endpoint, &security);
  (void)dealer.send(replay::hello_frame(0, 0xbad), zmq::send_flags::dontwait);
  (void)dealer.send(replay::insert_frame(0, 0, 0xbad, 3, 1, 3e38f), zmq::send_flags::dontwait);
  zmq::pollitem_t item{dealer.handle(), 0, ZMQ_POLLIN, 0};
  return bus::poll(&item, 1, 300) > 0;
}

TEST(StreamTakeoverTest, StrangersWithoutTheRunSecretCannotTakeAnActorsStreamOver) {
  TempDir dir;
  const fs::path config = dir.path() / "run.toml";
  write_config(config, dir.path() / "runs");
  const fs::path run_dir = dir.path() / "runs" / "neighbours";
  Subprocess::Options o;
  o.argv = {std::string(POLYAK_BIN_DIR) + "/polyak", "train", config.string(), "--quiet"};
  o.log_path = (dir.path() / "train.out").string();
  Subprocess train(std::move(o));

  // Both shards serve and have inserts: the actors' streams exist.
  const auto until = std::chrono::steady_clock::now() + 30s;
  auto serving = [&] {
    return read_csv(run_dir / "replay-0.csv").size() >= 2 && read_csv(run_dir / "replay-1.csv").size() >= 2;
  };
  while (!serving() && std::chrono::steady_clock::now() < until && !train.poll()) std::this_thread::sleep_for(20ms);
  ASSERT_TRUE(serving()) << slurp(dir.path() / "train.out");
  std::vector<std::string> shards;
  for (const auto& p : test::run_processes(run_dir.string())) {
    if (p.program == "polyak-replay") shards.push_back(p.flag("--bind"));
  }
  ASSERT_EQ(shards.size(), 2u);

  zmq::context_t context(1);
  const bus::Security plain;
  const bus::Security wrong(context, bus::generate_run_secret(), bus::Role::kClient);
  for (const auto& shard : shards) {
    EXPECT_FALSE(hijack_answered(context, shard, plain)) << shard << " answered a client without the run secret";
    EXPECT_FALSE(hijack_answered(context, shard, wrong)) << shard << " answered a client with a wrong secret";
  }
  EXPECT_FALSE(train.poll()) << "the run ended before the strangers were done: the check proves nothing";

  if (!train.wait_for(60s)) {
    train.stop(5s);
    FAIL() << "the run did not finish within 60 s of the hijack attempts:\n" << slurp(dir.path() / "train.out");
  }
  const std::string out = slurp(dir.path() / "train.out");
  ASSERT_TRUE(WIFEXITED(*train.wait_status()) && WEXITSTATUS(*train.wait_status()) == 0) << out;
  // The whole budget, and a final evaluation of a run that learned from its actors'
  // transitions, not from a stranger's (the insert above carries a reward of 3e38, which
  // would make the losses NaN): >= -200, as undisturbed.
  std::smatch m;
  ASSERT_TRUE(std::regex_search(out, m, std::regex(R"(final eval return: (-?[0-9.]+) ± [0-9.]+ \(10 episodes\) after (\d+) env steps)")))
      << out;
  EXPECT_EQ(m[2], "12000") << out;
  std::printf("final evaluation %s (10 episodes)\n", m[1].str().c_str());
  EXPECT_GE(std::stod(m[1]), -200.0) << out;
  EXPECT_THAT(out, ::testing::Not(::testing::HasSubstr("restart"))) << "a role died";
  EXPECT_THAT(slurp(run_dir / "logs" / "actor-0.log"), ::testing::Not(::testing::HasSubstr("rejected")));
  for (int s = 0; s < 2; ++s) {
    const std::string log = slurp(run_dir / "logs" / ("replay-" + std::to_string(s) + ".log"));
    EXPECT_THAT(log, ::testing::HasSubstr("does not present this run's secret")) << "shard " << s;  // the wrong secret
    std::smatch refused;
    ASSERT_TRUE(std::regex_search(log, refused, std::regex(R"((\d+) clients refused)"))) << log;
    EXPECT_GE(std::stoi(refused[1]), 2) << log;  // the plain client and the wrong secret
  }
  // Ledgers intact: each actor's acknowledged batches to each shard are 0, 1, 2, ... with none missing.
  for (int a = 0; a < 2; ++a) {
    std::map<int, uint64_t> next;  // shard -> next sequence expected
    for (const auto& row : read_csv(run_dir / ("acks-" + std::to_string(a) + ".csv"))) {
      if (row.empty() || row[0] == "actor") continue;
      ASSERT_EQ(row.size(), 4u);
      EXPECT_EQ(std::stoull(row[2]), next[std::stoi(row[1])]++) << "actor " << a << ", shard " << row[1];
    }
    EXPECT_EQ(next.size(), 2u) << "actor " << a << " reached both shards";
  }
  EXPECT_EQ(bus::read_run_secret((run_dir / "secret").string()).size(), 64u);  // the run had its secret
}

}  // namespace
}  // namespace polyak
