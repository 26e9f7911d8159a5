// The README's quick start, command by command, on a tiny budget: train a zoo entry with the
// status line, then plot, evaluate, make a GIF, export, bench and print the config of that
// run. Each must exit 0 and leave what the README says it leaves.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <iterator>
#include <string>
#include <unistd.h>

#include "tests/support/command.h"

namespace {
namespace fs = std::filesystem;

using Output = polyak::test::CommandOutput;
using polyak::test::run_command;
const auto run = run_command;

std::string head(const fs::path& path, size_t n) {
  std::ifstream in(path, std::ios::binary);
  std::string bytes(n, '\0');
  in.read(bytes.data(), std::streamsize(n));
  return bytes.substr(0, size_t(in.gcount()));
}

TEST(QuickstartTest, EveryCommandOfTheReadmeRunsOnATinyBudget) {
  const fs::path dir = fs::temp_directory_path() / ("polyak-quickstart-" + std::to_string(getpid()));
  fs::remove_all(dir);
  fs::create_directories(dir);
  const std::string polyak = std::string(POLYAK_BIN_DIR) + "/polyak";
  const std::string tiny = " --set learner.hidden=[16,16] --set run.total_env_steps=1500 --set actor.random_steps=500"
                           " --set replay.min_size=500 --set eval.every_env_steps=500 --set eval.episodes=2"
                           " --set learner.metrics_every_s=0.1";
  const fs::path run_dir = dir / "pendulum";

  // train ENV_ID, with the status line a terminal would get.
  const auto train = run(polyak + " train Pendulum-v1 --set run.name=pendulum --set run.runs_dir=" + dir.string() + tiny +
                         " --progress always");
  ASSERT_EQ(train.status, 0) << train.text;
  EXPECT_NE(train.text.find("\r\x1b[Kenv steps "), std::string::npos) << train.text;
  EXPECT_NE(train.text.find("final eval return: "), std::string::npos) << train.text;
  EXPECT_NE(head(run_dir / "version.txt", 64), "");
  bool events = false;
  for (const auto& f : fs::directory_iterator(run_dir / "tb")) {
    events = events || f.path().filename().string().rfind("events.out.tfevents.", 0) == 0;
  }
  EXPECT_TRUE(events) << "no TensorBoard events file in " << (run_dir / "tb");

  // plot -> RUN/learning_curve.png
  const auto plot = run(polyak + " plot " + run_dir.string());
  EXPECT_EQ(plot.status, 0) << plot.text;
  EXPECT_EQ(head(run_dir / "learning_curve.png", 8), "\x89PNG\r\n\x1a\n");

  // eval on fresh seeds: 2 episodes x 2 seeds.
  const auto eval = run(polyak + " eval " + run_dir.string() + " --episodes 2 --seeds 1,2");
  EXPECT_EQ(eval.status, 0) << eval.text;
  EXPECT_NE(eval.text.find("over 4 episodes"), std::string::npos) << eval.text;

  // eval --video -> a GIF.
  const fs::path gif = dir / "pendulum.gif";
  const auto video = run(polyak + " eval " + run_dir.string() + " --episodes 1 --max-steps 20 --video " + gif.string() +
                         " --video-every 2");
  EXPECT_EQ(video.status, 0) << video.text;
  EXPECT_EQ(head(gif, 6), "GIF89a");

  // export -> ONNX (a protobuf ModelProto: field 1, ir_version, comes first).
  const fs::path onnx = dir / "policy.onnx";
  const auto exported = run(polyak + " export " + run_dir.string() + " --out " + onnx.string());
  EXPECT_EQ(exported.status, 0) << exported.text;
  EXPECT_EQ(head(onnx, 1), "\x08");

  // bench and config of the zoo entry.
  const auto bench = run(polyak + " bench Pendulum-v1 --seconds 0.1 --set learner.hidden=[16,16]");
  EXPECT_EQ(bench.status, 0) << bench.text;
  EXPECT_NE(bench.text.find("updates/s"), std::string::npos) << bench.text;
  const auto config = run(polyak + " config Pendulum-v1 --set learner.tau=0.01");
  EXPECT_EQ(config.status, 0) << config.text;
  EXPECT_NE(config.text.find("tau = 0.01"), std::string::npos) << config.text;
  fs::remove_all(dir);
}

}  // namespace
