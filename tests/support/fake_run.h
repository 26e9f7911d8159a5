// A run directory as `polyak train` leaves it, made in milliseconds: config.toml and a
// checkpoint of an untrained 16-16 Pendulum-v1 TD3 (its actor is random but fixed, which
// is all evaluation needs), plus eval.csv rows when asked.
#pragma once

#include "tests/support/command.h"

#include <sys/wait.h>
#include <unistd.h>

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <string>

#include "common/config.h"
#include "learner/checkpoint.h"
#include "learner/td3.h"

namespace polyak::test {

struct FakeRun {
  static constexpr uint64_t kSeed = 5;
  static constexpr int kEvalEpisodes = 3;

  // Writes DIR/config.toml (run.seed kSeed, eval.episodes kEvalEpisodes) and DIR/checkpoint.
  static void write(const std::filesystem::path& dir) {
    std::filesystem::create_directories(dir);
    RunConfig config;
    config.run.env = "Pendulum-v1";
    config.run.seed = kSeed;
    config.learner.hidden = {16, 16};
    config.eval.episodes = kEvalEpisodes;
    std::ofstream(dir / "config.toml") << to_toml(config);
    learner::Td3Options o;
    o.obs_dim = 3;
    o.action_dim = 1;
    o.hidden = config.learner.hidden;
    o.seed = 1;
    learner::Td3 algorithm(o);
    learner::save_run_checkpoint(dir.string(), algorithm, {"Pendulum-v1", "td3", 0, 0}, 1);
  }
};

// A fresh directory under /tmp named after the running test, removed at the end.
class ScratchDir {
 public:
  explicit ScratchDir(const std::string& name)
      : path_(std::filesystem::temp_directory_path() / ("polyak-" + name + "-" + std::to_string(getpid()))) {
    std::filesystem::remove_all(path_);
    std::filesystem::create_directories(path_);
  }
  ~ScratchDir() { std::filesystem::remove_all(path_); }
  const std::filesystem::path& path() const { return path_; }

 private:
  std::filesystem::path path_;
};

struct Output {
  int status = -1;  // exit code
  std::string text;  // stdout and stderr
};

inline Output run_polyak(const std::string& arguments, const std::string& environment = "") {
  const auto out = run_command(environment + " " + POLYAK_BIN_DIR + "/polyak " + arguments);
  return {out.status, out.text};
}

}  // namespace polyak::test
