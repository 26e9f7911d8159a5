// Two runs on one network.base_port (issue 16, finding 1): the second used to start anyway,
// its servers failing with "Address already in use" while its actors connected to the first
// run's shards. Now it refuses to start (exit 2) naming the port and the process holding it,
// leaves no run directory, and the first run finishes unharmed.
#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <sys/wait.h>

#include <chrono>
#include <cstdio>
#include <fstream>
#include <random>
#include <string>
#include <thread>
#include <zmq.hpp>

#include "common/subprocess.h"
#include "deploy/port_check.h"
#include "tests/support/command.h"
#include "tests/support/files.h"
#include "tests/support/learning_run.h"

namespace polyak {
namespace {
namespace fs = std::filesystem;
using namespace std::chrono_literals;
using ::testing::AllOf;
using ::testing::HasSubstr;
using test::slurp;

// The first of 4 free ports in a row below the ephemeral range (32768 on: there, the run's
// own outgoing connections could take one before its server binds it); 0 if none found.
int four_free_ports() {
  zmq::context_t context(1);
  std::mt19937 pick(std::random_device{}());
  for (int attempt = 0; attempt < 50; ++attempt) {
    const int first = 20000 + int(pick() % 12000);
    try {
      std::vector<zmq::socket_t> probes;
      for (int i = 0; i < 4; ++i) {
        probes.emplace_back(context, zmq::socket_type::pair).set(zmq::sockopt::linger, 0);
        probes.back().bind("tcp://127.0.0.1:" + std::to_string(first + i));
      }
      return first;
    } catch (const zmq::error_t&) {
    }
  }
  return 0;
}

// 2 actors and 2 shards on loopback TCP from base_port: the learner binds base_port
// (weights) and the shards base_port + 2 and + 3.
void write_config(const fs::path& path, const std::string& name, const fs::path& runs, int base_port) {
  auto run = test::learning_pendulum(name, runs);
  run["network"] = {{"transport", "\"tcp\""}, {"host", "\"127.0.0.1\""}, {"base_port", std::to_string(base_port)}};
  run.write(path);
}

TEST(PortCollisionTest, ASecondRunOnTheSameBasePortRefusesToStartNamingThePortAndItsHolder) {
  TempDir dir;
  const int base_port = four_free_ports();
  ASSERT_GT(base_port, 0) << "no four free ports in a row";
  write_config(dir.path() / "first.toml", "first", dir.path() / "runs", base_port);
  write_config(dir.path() / "second.toml", "second", dir.path() / "runs", base_port);
  Subprocess::Options o;
  o.argv = {std::string(POLYAK_BIN_DIR) + "/polyak", "train", (dir.path() / "first.toml").string(), "--quiet"};
  o.log_path = (dir.path() / "first.out").string();
  Subprocess first(std::move(o));
  // The first run is up: its learner holds base_port (weights) and its last shard base_port + 3.
  auto held = [&](int port) { return deploy::first_busy_port("127.0.0.1", {port}).has_value(); };
  const auto until = std::chrono::steady_clock::now() + 30s;
  while (!(held(base_port) && held(base_port + 3)) && std::chrono::steady_clock::now() < until && !first.poll()) {
    std::this_thread::sleep_for(20ms);
  }
  ASSERT_FALSE(first.poll()) << slurp(dir.path() / "first.out");
  ASSERT_TRUE(held(base_port) && held(base_port + 3)) << slurp(dir.path() / "first.out");

  const auto second = test::run_command(std::string(POLYAK_BIN_DIR) + "/polyak train " +
                                        (dir.path() / "second.toml").string() + " --quiet");
  EXPECT_EQ(second.status, 2) << second.text;
  EXPECT_THAT(second.text, AllOf(HasSubstr("network.base_port " + std::to_string(base_port)),
                                 HasSubstr("port " + std::to_string(base_port) + " on 127.0.0.1 is in use by pid "),
                                 HasSubstr("(polyak-learner)")));  // the first run's learner binds the weights port
  EXPECT_FALSE(fs::exists(dir.path() / "runs" / "second")) << "a refused run left its directory behind";

  if (!first.wait_for(60s)) {
    first.stop(5s);
    FAIL() << "the first run did not finish within 60 s:\n" << slurp(dir.path() / "first.out");
  }
  const std::string out = slurp(dir.path() / "first.out");
  ASSERT_TRUE(WIFEXITED(*first.wait_status()) && WEXITSTATUS(*first.wait_status()) == 0) << out;
  EXPECT_THAT(out, ::testing::Not(HasSubstr("restart")));
  // The first run's actors never spoke to the second run's servers (there were none): it
  // trained undisturbed.
  std::printf("first run: final evaluation %.1f (10 episodes)\n", test::final_eval_return(out));
  EXPECT_GE(test::final_eval_return(out), -200.0) << out;
}

}  // namespace
}  // namespace polyak
