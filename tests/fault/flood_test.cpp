// Hostile local clients flooding a replay shard during a short Pendulum-v1 run (2 actors,
// 1 shard: nothing to sample around, a learner): a flood of sample requests from one and
// from many identities, and a flood of hellos for actor ids the run does not have. Each
// time the run finishes within its deadline, the shard's parked samples stay within their
// bound, its journal and memory do not grow with the flood, and its log stays small (each
// rejected request kind is logged at most once a second, with a count).
#include <gtest/gtest.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <map>
#include <memory>
#include <regex>
#include <string>
#include <thread>
#include <vector>
#include <zmq.hpp>

#include "common/bus.h"
#include "common/config.h"
#include "common/security.h"
#include "tests/replay/request_frames.h"
#include "tests/support/files.h"
#include "tests/support/learning_run.h"
#include "tests/support/run_processes.h"

namespace polyak {
namespace {
namespace fs = std::filesystem;

using test::read_csv;
using test::slurp;

// From the end of the flood: the whole run takes ~8 s undisturbed; a learner wedged by the
// flood (0 updates/s) fails here instead of hanging.
constexpr double kRunDeadlineS = 45;

class FloodTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() / ("polyak-flood-" + std::to_string(getpid()));
    fs::remove_all(dir_);
    fs::create_directories(dir_);
    run_dir_ = dir_ / "runs" / "flood";
    out_path_ = (dir_ / "train.out").string();
  }
  void TearDown() override {
    if (train_ > 0 && waitpid(train_, nullptr, WNOHANG) == 0) {
      kill(train_, SIGINT);
      waitpid(train_, nullptr, 0);
    }
    fs::remove_all(dir_);
  }

  // `selector` "uniform" keeps the journal to transitions and stream records (prioritized
  // replay journals every priority update too).
  void start_run(const std::string& selector = "prioritized") {
    const fs::path config_path = dir_ / "flood.toml";
    auto run = test::learning_pendulum("flood", dir_ / "runs", 12000);
    run["topology"]["shards"] = "1";
    run["replay"]["selector"] = "\"" + selector + "\"";
    run["replay"]["durability"] = "\"fsync\"";  // every journal commit an fdatasync: a hello each would show
    run.write(config_path);
    train_ = fork();
    ASSERT_GE(train_, 0);
    if (train_ == 0) {
      freopen(out_path_.c_str(), "w", stdout);
      dup2(fileno(stdout), 2);
      const std::string bin = std::string(POLYAK_BIN_DIR) + "/polyak";
      execl(bin.c_str(), bin.c_str(), "train", config_path.c_str(), "--quiet", nullptr);
      _exit(127);
    }
  }

  // The shard's newest metrics row by column name (empty before the first row).
  std::map<std::string, double> shard_row() const {
    const auto rows = read_csv(run_dir_ / "replay-0.csv");
    std::map<std::string, double> row;
    if (rows.size() < 2 || rows.back().size() != rows[0].size()) return row;
    for (size_t c = 0; c < rows[0].size(); ++c) row[rows[0][c]] = std::stod(rows.back()[c]);
    return row;
  }
  // The largest value column `name` of the shard's metrics ever had.
  double shard_max(const std::string& name) const {
    const auto rows = read_csv(run_dir_ / "replay-0.csv");
    double most = 0;
    for (size_t c = 0; c < rows[0].size(); ++c) {
      if (rows[0][c] != name) continue;
      for (size_t r = 1; r < rows.size(); ++r) {
        if (rows[r].size() == rows[0].size()) most = std::max(most, std::stod(rows[r][c]));
      }
    }
    return most;
  }

  // The shard process's resident memory, bytes (0 if it is not running).
  double shard_rss() const {
    for (const auto& p : test::run_processes(run_dir_.string())) {
      if (p.program != "polyak-replay") continue;
      const std::string status = slurp("/proc/" + std::to_string(p.pid) + "/status");
      const auto at = status.find("VmRSS:");
      if (at != std::string::npos) return std::stod(status.substr(at + 6)) * 1024;
    }
    return 0;
  }

  // Waits until the shard holds `inserts` (the learner is sampling by then); returns the
  // shard's --bind endpoint.
  std::string wait_for_shard(double inserts) {
    for (int i = 0; i < 1200; ++i) {  // 60 s
      std::this_thread::sleep_for(std::chrono::milliseconds(50));
      const auto row = shard_row();
      if (!row.empty() && row.at("inserts") >= inserts) {
        for (const auto& p : test::run_processes(run_dir_.string())) {
          if (p.program == "polyak-replay") return p.flag("--bind");
        }
      }
    }
    ADD_FAILURE() << "the shard never reached " << inserts << " inserts:\n" << slurp(out_path_);
    return "";
  }

  // Who floods: a participant holding the run's secret (a buggy script of the run's own
  // user, the worst case), or a stranger (another user: the secret is in a 0600 file) who
  // guessed a wrong one.
  enum class Flooder { kParticipant, kStranger };

  // Sends `per_socket` frames made by `frame(i)` from each of `sockets` DEALERs; never
  // blocks (a full queue drops the rest) and reads no reply.
  template <class Frame>
  void flood(const std::string& endpoint, int sockets, int per_socket, Frame&& frame,
             Flooder who = Flooder::kParticipant) const {
    zmq::context_t context(1);
    const auto security =
        who == Flooder::kParticipant
            ? bus::Security::from_config(context, load_config((run_dir_ / "config.toml").string()), bus::Role::kClient)
            : std::make_unique<bus::Security>(context, std::string(32, 'g'), bus::Role::kClient);
    std::vector<std::unique_ptr<zmq::socket_t>> clients;
    for (int s = 0; s < sockets; ++s) {
      clients.push_back(std::make_unique<zmq::socket_t>(context, zmq::socket_type::dealer));
      clients.back()->set(zmq::sockopt::sndhwm, 0);  // queue all of it: the shard sees the whole flood
      clients.back()->set(zmq::sockopt::linger, 2000);
      bus::connect(*clients.back(), endpoint, security.get());
    }
    for (int i = 0; i < per_socket; ++i) {
      for (int s = 0; s < sockets; ++s) {
        zmq::message_t f = frame(uint64_t(s) * uint64_t(per_socket) + uint64_t(i));
        (void)clients[size_t(s)]->send(f, zmq::send_flags::dontwait);
      }
    }
  }

  // The run ends on its own within the deadline, exit 0, with its final evaluation.
  void expect_run_finishes() {
    int status = 0;
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::duration<double>(kRunDeadlineS);
    while (waitpid(train_, &status, WNOHANG) == 0 && std::chrono::steady_clock::now() < deadline) {
      std::this_thread::sleep_for(std::chrono::milliseconds(50));
    }
    if (waitpid(train_, &status, WNOHANG) == 0) {
      kill(train_, SIGINT);
      waitpid(train_, &status, 0);
      train_ = -1;
      FAIL() << "the run did not finish within " << kRunDeadlineS << " s of the flood; output:\n" << slurp(out_path_);
    }
    train_ = -1;
    out_ = slurp(out_path_);
    ASSERT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 0) << out_;
    EXPECT_NE(out_.find("final eval return"), std::string::npos) << out_;
  }
  // The learner's updates, from the launcher's final line (-1 if missing).
  double final_updates() const {
    std::smatch m;
    if (!std::regex_search(out_, m, std::regex(R"(after (\d+) env steps, (\d+) updates)"))) return -1;
    std::printf("%s env steps, %s updates\n", m[1].str().c_str(), m[2].str().c_str());
    return std::stod(m[2]);
  }
  void expect_small_log() const {
    const auto bytes = fs::file_size(run_dir_ / "logs" / "replay-0.log");
    std::printf("replay-0.log: %llu bytes\n", static_cast<unsigned long long>(bytes));
    EXPECT_LT(bytes, 200u << 10) << "the shard's log grew with the flood";
  }

  fs::path dir_, run_dir_;
  std::string out_path_, out_;
  pid_t train_ = -1;
};

TEST_F(FloodTest, ARunFinishesThroughASampleFloodFromOneAndFromManyClients) {
  start_run();
  const std::string endpoint = wait_for_shard(1500);
  ASSERT_FALSE(endpoint.empty());
  const auto before = shard_row();
  const double rss_before = shard_rss();
  flood(endpoint, /*sockets=*/1, /*per_socket=*/60000, [](uint64_t i) { return replay::sample_frame(i, 100); });
  flood(endpoint, /*sockets=*/200, /*per_socket=*/200, [](uint64_t i) { return replay::sample_frame(i, 100); });
  std::this_thread::sleep_for(std::chrono::seconds(1));  // a metrics row from during the flood
  const double rss_during = shard_rss();
  expect_run_finishes();
  std::printf("shard memory %.1f -> %.1f MB during the flood (resident; ZeroMQ's queues included), its own "
              "structures %.2f -> at most %.2f MB\n",
              rss_before / 1e6, rss_during / 1e6, before.at("memory_bytes") / 1e6, shard_max("memory_bytes") / 1e6);
  EXPECT_LT(shard_max("memory_bytes") - before.at("memory_bytes"), 1e6);  // 211k parked requests were 20 MB
  EXPECT_LT(rss_during - rss_before, 64e6);       // ZeroMQ's queues are bounded by their high-water marks
  // The rate limiter holds updates per env step at samples_per_insert / batch_size = 1 past
  // min_size: ~11000 undisturbed. Unbounded, the flood's 100k parked requests took the whole
  // budget: the actors raced through it and the run "finished" with ~700 updates. Bounded,
  // a flood still takes the share its accepted requests are charged while it lasts (any
  // participant that holds the run's secret samples like the learner):
  // ~5000 updates here.
  EXPECT_GE(final_updates(), 2500) << out_;
  const double pending = shard_max("pending_samples"), refused = shard_row().at("refused_samples");
  std::printf("at most %.0f sample requests parked; %.0f refused\n", pending, refused);
  EXPECT_LE(pending, 16 * (4 * 2 + 8));           // the shard's total bound (learner.prefetch 2)
  EXPECT_GT(refused, 0);                          // the flood was refused, and counted
  expect_small_log();
}

// The flood the issue reported (300k sample requests wedged the learner), from another
// user: every connection is refused at the handshake, so the run does not notice it.
TEST_F(FloodTest, AStrangersSampleFloodIsRefusedAtTheHandshakeAndTheRunLearnsAsUndisturbed) {
  start_run();
  const std::string endpoint = wait_for_shard(1500);
  ASSERT_FALSE(endpoint.empty());
  const auto before = shard_row();
  flood(endpoint, /*sockets=*/1, /*per_socket=*/200000, [](uint64_t i) { return replay::sample_frame(i, 50); },
        Flooder::kStranger);
  flood(endpoint, /*sockets=*/100, /*per_socket=*/1000, [](uint64_t i) { return replay::sample_frame(i, 50); },
        Flooder::kStranger);
  expect_run_finishes();
  EXPECT_GE(final_updates(), 10000) << out_;  // ~11000 undisturbed: one update per env step past min_size
  const auto after = shard_row();
  EXPECT_GE(after.at("refused_clients") - before.at("refused_clients"), 101);  // each connection, at its handshake
  EXPECT_EQ(after.at("rejected"), before.at("rejected"));  // not one request reached the shard
  const double final_return = test::final_eval_return(out_);
  std::printf("final evaluation %.1f (10 episodes)\n", final_return);
  EXPECT_GE(final_return, -200.0) << out_;
  expect_small_log();
}

TEST_F(FloodTest, AHelloFloodForActorIdsTheRunDoesNotHaveIsRefusedAndCostsNoJournal) {
  start_run("uniform");
  const std::string endpoint = wait_for_shard(1500);
  ASSERT_FALSE(endpoint.empty());
  const auto before = shard_row();
  const double rss_before = shard_rss();
  // Ids 2 up: the run has actors 0 and 1 (a hello for those would take their streams).
  flood(endpoint, /*sockets=*/10, /*per_socket=*/10000, [](uint64_t i) { return replay::hello_frame(uint32_t(2 + i), i + 1); });
  std::this_thread::sleep_for(std::chrono::seconds(2));  // the flood arrives
  const auto during = shard_row();
  const double rss_during = shard_rss();
  expect_run_finishes();
  const auto after = shard_row();
  std::printf("journal %.0f -> %.0f bytes, shard memory %.1f -> %.1f MB, %.0f rejected\n", before.at("journal_bytes"),
              after.at("journal_bytes"), rss_before / 1e6, rss_during / 1e6, after.at("rejected"));
  EXPECT_GE(after.at("rejected"), 100000);        // every hello refused
  EXPECT_GE(final_updates(), 8000) << out_;
  // The run's own inserts: 12000 transitions of ~60 bytes (~0.7 MB); 100k hellos would add 5.5 MB.
  EXPECT_LT(after.at("journal_bytes"), 2e6);
  EXPECT_LT(during.at("memory_bytes") - before.at("memory_bytes"), 1e6);  // 100k streams were 10 MB
  EXPECT_LT(rss_during - rss_before, 64e6);       // ZeroMQ's queues are bounded by their high-water marks
  const double final_return = test::final_eval_return(out_);
  std::printf("final evaluation %.1f (10 episodes)\n", final_return);
  EXPECT_GE(final_return, -200.0) << out_;
  expect_small_log();
}

}  // namespace
}  // namespace polyak
