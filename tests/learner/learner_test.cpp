// The learner's episode-report receiver against hostile reports: read_episode_report
// refuses each naming the problem, and a live learner loop keeps writing the valid reports
// that follow into episodes.csv, counting the refused ones.
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <unistd.h>

#include <atomic>
#include <chrono>
#include <filesystem>
#include <functional>
#include <limits>
#include <string>
#include <thread>
#include <vector>

#include "actor/envs/spec.h"
#include "learner/algorithm.h"
#include "learner/checkpoint.h"
#include "learner/learner.h"
#include "polyak/proto/control.capnp.h"
#include "polyak/proto/episodes.capnp.h"
#include "tests/support/files.h"
#include "tests/support/hostile_frames.h"
#include "tests/support/tfevents.h"

namespace polyak::learner {
namespace {

namespace fs = std::filesystem;
using ::testing::HasSubstr;
using test::bytes_of;
using test::frame_of;

// Two actors on Pendulum-v1 (time limit 200 steps), 20000 env steps in all.
const EpisodeLimits kLimits{2, 200, 20000};

// A valid report of actor 1's episode (200 steps, truncated), changed by `spoil`.
std::string report_frame(const std::function<void(proto::EpisodeReport::Builder)>& spoil = {}) {
  capnp::MallocMessageBuilder message;
  auto r = message.initRoot<proto::EpisodeReport>();
  r.setActorId(1);
  r.setEnvSteps(600);
  r.setEpisodeReturn(-1234.5);
  r.setLength(200);
  r.setPolicyVersion(3);
  if (spoil) spoil(r);
  return bytes_of(bus::to_frame(message));
}

// The problem read_episode_report names ("" if it accepts the report).
std::string problem_of(const std::string& bytes) {
  try {
    bus::InboundMessage message(frame_of(bytes));
    (void)read_episode_report(message, kLimits);
    return "";
  } catch (const bus::BadMessage& e) {
    return e.what();
  }
}

using Hostile = test::HostileMessage;

std::vector<Hostile> hostile_reports() {
  const double nan = std::numeric_limits<double>::quiet_NaN(), inf = std::numeric_limits<double>::infinity();
  capnp::MallocMessageBuilder shutdown;
  shutdown.initRoot<proto::Broadcast>().initShutdown().setReason("training finished");
  std::string huge_root = report_frame();
  test::set_word(huge_root, 1, 0x0000FFFF00000000ull);  // root: a struct of 65535 data words
  return {
      {"garbage bytes", test::garbage(), "invalid Cap'n Proto framing"},
      {"a 5-byte frame", "12345", "5 bytes is not a whole number of 8-byte words"},
      {"an empty frame", "", "empty frame"},
      {"a truncated report", test::truncated(report_frame(), 3), "invalid Cap'n Proto framing"},
      {"a root struct larger than the message", huge_root, "malformed Cap'n Proto message"},
      {"a pointer cycle with actor id 7", test::pointer_cycle(7), "actor id out of range; this run has actors 0 to 1"},
      {"an actor id out of range", report_frame([](auto r) { r.setActorId(2); }), "actor id out of range"},
      {"a NaN return", report_frame([=](auto r) { r.setEpisodeReturn(nan); }), "return nan is not finite"},
      {"an infinite return", report_frame([=](auto r) { r.setEpisodeReturn(-inf); }), "return -inf is not finite"},
      {"a length of 0", report_frame([](auto r) { r.setLength(0); }), "length 0 outside 1 to 200"},
      {"a length beyond the time limit", report_frame([](auto r) { r.setLength(201); }), "length 201 outside 1 to 200"},
      {"fewer env steps than the episode", report_frame([](auto r) { r.setEnvSteps(199); }),
       "env steps 199 outside 200 (the episode's length) to 20000"},
      {"more env steps than the run", report_frame([](auto r) { r.setEnvSteps(20001); }), "env steps 20001 outside"},
      {"a negative blocked time", report_frame([](auto r) { r.setBlockedSeconds(-1.0); }), "blocked time -1.000000 s is not a finite time >= 0"},
      {"a NaN blocked time", report_frame([=](auto r) { r.setBlockedSeconds(nan); }), "blocked time nan s is not a finite time >= 0"},
      {"a broadcast on the episode socket", bytes_of(bus::to_frame(shutdown)), "episode report of actor 2: actor id out of range"},
  };
}

TEST(EpisodeReportTest, RefusesEveryHostileReportNamingTheProblem) {
  for (const Hostile& h : hostile_reports()) {
    SCOPED_TRACE(h.name);
    EXPECT_THAT(problem_of(h.bytes), HasSubstr(h.problem));
  }
  EXPECT_EQ(problem_of(report_frame()), "");  // and a valid one still passes
}

TEST(EpisodeReportTest, ReadsEveryField) {
  bus::InboundMessage message(frame_of(report_frame([](auto r) {
    r.setTerminated(true);
    r.setBlockedSeconds(2.5);
  })));
  const ReportedEpisode e = read_episode_report(message, kLimits);
  EXPECT_EQ(e.actor, 1u);
  EXPECT_EQ(e.env_steps, 600u);
  EXPECT_EQ(e.episode_return, -1234.5);
  EXPECT_EQ(e.length, 200u);
  EXPECT_EQ(e.policy_version, 3u);
  EXPECT_TRUE(e.terminated);
  EXPECT_EQ(e.blocked_s, 2.5);
}

// A learner of two actors on Pendulum-v1 with tiny networks whose replay endpoint nobody
// serves: it never trains, but it receives reports, evaluates and checkpoints.
RunConfig untrained_learner_config() {
  RunConfig config;
  config.topology.actors = 2;
  config.learner.hidden = {8};
  config.learner.batch_size = 4;
  config.learner.checkpoint_every = 0;
  config.eval.episodes = 1;
  return config;
}

LearnerEndpoints endpoints_in(const fs::path& dir) {
  LearnerEndpoints endpoints;
  endpoints.replay = {"ipc://" + (dir / "replay").string()};  // nobody there
  endpoints.weights = "ipc://" + (dir / "weights").string();
  endpoints.episodes = "ipc://" + (dir / "episodes").string();
  return endpoints;
}

// The events of `tag` in one events file.
std::vector<test::TfEvent> curve_of(const fs::path& events_file, const std::string& tag) {
  std::vector<test::TfEvent> points;
  for (const auto& e : test::read_tf_events(events_file)) {
    if (e.has_summary && e.tag == tag) points.push_back(e);
  }
  return points;
}

// A whole learner receiving the hostile reports and then a valid one on its episode socket.
TEST(LearnerLoopTest, KeepsWritingEpisodesAfterHostileReportsAndCountsThem) {
  const fs::path dir = fs::temp_directory_path() / ("polyak-learner-loop-" + std::to_string(getpid()));
  fs::remove_all(dir);
  fs::create_directories(dir);
  const RunConfig config = untrained_learner_config();
  const LearnerEndpoints endpoints = endpoints_in(dir);
  std::atomic<bool> stop{false};
  LearnerResult result;
  std::thread learner([&] { result = run_learner(config, endpoints, (dir / "run").string(), unix_seconds(), -1, stop); });

  zmq::context_t context(1);
  zmq::socket_t push(context, zmq::socket_type::push);
  bus::configure_socket(push);
  bus::connect(push, endpoints.episodes);
  const auto hostile = hostile_reports();
  for (const Hostile& h : hostile) ASSERT_TRUE(push.send(frame_of(h.bytes), zmq::send_flags::none));
  ASSERT_TRUE(push.send(frame_of(report_frame()), zmq::send_flags::none));

  const fs::path episodes = dir / "run" / "episodes.csv";
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(20);
  while (test::read_csv(episodes).size() < 2 && std::chrono::steady_clock::now() < deadline) {
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  stop = true;
  learner.join();

  const auto rows = test::read_csv(episodes);
  ASSERT_EQ(rows.size(), 2u);                 // the header and the valid report only
  EXPECT_EQ(rows[1][0], "1");                 // actor
  EXPECT_EQ(rows[1][3], "200");               // length
  EXPECT_EQ(result.rejected_reports, hostile.size());

  // The TensorBoard curves hold the valid episode only, and the final evaluation as
  // eval.csv has it.
  const auto files = test::tf_event_files(dir / "run" / "tb");
  ASSERT_EQ(files.size(), 1u);
  const auto returns = curve_of(files[0], "episode/return");
  ASSERT_EQ(returns.size(), 1u);
  EXPECT_EQ(returns[0].simple_value, -1234.5f);
  const auto lengths = curve_of(files[0], "episode/length");
  ASSERT_EQ(lengths.size(), 1u);
  EXPECT_EQ(lengths[0].simple_value, 200.0f);
  const auto eval = test::read_csv(dir / "run" / "eval.csv");
  const auto eval_curve = curve_of(files[0], "eval/return_mean");
  ASSERT_EQ(eval.size(), 2u);  // the header and the final evaluation
  ASSERT_EQ(eval_curve.size(), 1u);
  EXPECT_FLOAT_EQ(eval_curve[0].simple_value, std::stof(eval[1][4]));  // return_mean; the csv has 9 digits
  EXPECT_EQ(eval_curve[0].step, std::stoll(eval[1][0]));               // env_steps
  fs::remove_all(dir);
}

TEST(LearnerLoopTest, AResumedLearnerAddsAnEventsFileAndTheOldOneStays) {
  const fs::path dir = fs::temp_directory_path() / ("polyak-learner-resume-" + std::to_string(getpid()));
  fs::remove_all(dir);
  fs::create_directories(dir);
  const RunConfig config = untrained_learner_config();
  const std::atomic<bool> stop{true};  // each start only evaluates and checkpoints
  (void)run_learner(config, endpoints_in(dir), (dir / "run").string(), unix_seconds(), -1, stop);
  ASSERT_EQ(test::tf_event_files(dir / "run" / "tb").size(), 1u);
  (void)run_learner(config, endpoints_in(dir), (dir / "run").string(), unix_seconds(), -1, stop);  // resumes

  const auto files = test::tf_event_files(dir / "run" / "tb");
  ASSERT_EQ(files.size(), 2u);
  for (const auto& f : files) {
    SCOPED_TRACE(f.string());
    const auto events = test::read_tf_events(f);
    ASSERT_FALSE(events.empty());
    EXPECT_EQ(events[0].file_version, "brain.Event:2");
    EXPECT_EQ(curve_of(f, "eval/return_mean").size(), 1u);  // each start's final evaluation
  }
  fs::remove_all(dir);
}

// A resume whose shards never confirm the checkpoint's env steps (a shard that failed to
// recover, here: nobody serving replay at all) stops without writing: no evaluation row at
// 0 env steps after the checkpoint's 1000, no metrics row, no checkpoint.
TEST(LearnerLoopTest, AResumeStoppedBeforeItsReplayConfirmedTheCheckpointWritesNothing) {
  const fs::path dir = fs::temp_directory_path() / ("polyak-learner-unconfirmed-" + std::to_string(getpid()));
  fs::remove_all(dir);
  fs::create_directories(dir);
  const RunConfig config = untrained_learner_config();
  const std::string run = (dir / "run").string();
  const std::atomic<bool> stop{true};
  (void)run_learner(config, endpoints_in(dir), run, unix_seconds(), -1, stop);  // a fresh run: 1 eval row
  // Its checkpoint, as if taken after 1000 env steps.
  const std::string checkpoint = newest_checkpoint(run);
  ASSERT_FALSE(checkpoint.empty());
  auto algorithm = make_algorithm(config, env_spec(config.run.env));
  (void)load_checkpoint(checkpoint, *algorithm);
  save_checkpoint(checkpoint, *algorithm, {"Pendulum-v1", "td3", 1000, 0});
  const std::string eval_before = test::slurp(dir / "run" / "eval.csv");
  const std::string metrics_before = test::slurp(dir / "run" / "metrics.csv");
  const std::string state_before = test::slurp(fs::path(checkpoint) / "state.bin");

  (void)run_learner(config, endpoints_in(dir), run, unix_seconds(), -1, stop);  // resumes; no shard answers
  EXPECT_EQ(test::slurp(dir / "run" / "eval.csv"), eval_before);
  EXPECT_EQ(test::slurp(dir / "run" / "metrics.csv"), metrics_before);
  EXPECT_EQ(test::slurp(fs::path(checkpoint) / "state.bin"), state_before);
  EXPECT_EQ(newest_checkpoint(run), checkpoint);
  fs::remove_all(dir);
}

TEST(LearnerLoopTest, WithTensorBoardOffThereIsNoTbFolder) {
  const fs::path dir = fs::temp_directory_path() / ("polyak-learner-no-tb-" + std::to_string(getpid()));
  fs::remove_all(dir);
  fs::create_directories(dir);
  RunConfig config = untrained_learner_config();
  config.learner.tensorboard = false;
  const std::atomic<bool> stop{true};
  (void)run_learner(config, endpoints_in(dir), (dir / "run").string(), unix_seconds(), -1, stop);
  EXPECT_TRUE(fs::exists(dir / "run" / "eval.csv"));
  EXPECT_FALSE(fs::exists(dir / "run" / "tb"));
  fs::remove_all(dir);
}

}  // namespace
}  // namespace polyak::learner
