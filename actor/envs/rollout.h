// The engine of `polyak rollout`: runs a policy in an environment for a few episodes and
// writes every step as a CSV row, for comparison with Gymnasium or for inspecting a policy.
//
// CSV format (one header, then one row per step):
//   episode,t,obs_0..obs_{k-1},action_0..action_{m-1},reward,terminated,truncated
// (without the obs_ columns when RolloutOptions::write_observations is false: an image's
// 27,648 values a row would make a CarRacing rollout gigabytes).
// Row t = 0 of each episode holds the observation after reset (or set_state), with empty
// action and reward fields and terminated = truncated = 0. Row t >= 1 holds the action
// applied at step t and the observation, reward and flags that step returned. Observations
// and actions are float32 and rewards double, each printed in the shortest form that reads
// back to the same value (std::to_chars), so files round-trip exactly.
#pragma once

#include <cstdint>
#include <optional>
#include <ostream>
#include <string>
#include <vector>

#include "actor/envs/env.h"
#include "common/policy.h"

namespace polyak {

class Canvas;

// Receives rendered frames during a rollout (the GIF of `polyak eval --video`). Only the
// frames it wants are rendered, so a sink that wants one episode costs nothing on the others.
class FrameSink {
 public:
  virtual ~FrameSink() = default;
  // Whether frame t of `episode` (t = 0: after reset) is wanted.
  virtual bool wants(int episode, int t) const = 0;
  // `frame` (Env::frame_size() pixels) is only valid during the call.
  virtual void add(const Canvas& frame, int episode, int t) = 0;
};

struct RolloutOptions {
  std::string env_id;  // checked against env.id() when not empty
  // Seeding, as a Gymnasium user does it: the first episode starts with reset(seed), later
  // episodes with reset() and so continue the environment's random stream.
  uint64_t seed = 0;
  // When not empty (one per episode), episode e starts with reset(episode_seeds[e]) instead:
  // evaluation, where every episode has a seed of its own. seed is then unused.
  std::vector<uint64_t> episode_seeds;
  // When set, every episode starts from this physical state (Env::set_state, values in the
  // order of Env::state_names()) instead of a random reset; seed is then unused.
  std::optional<std::vector<double>> state;
  int episodes = 1;
  // When set, an episode is also cut after this many steps (its last row then has
  // terminated = truncated = 0 unless the environment ended it there anyway).
  std::optional<int> max_steps;
  std::string out_path;  // for the CLI; run_rollout writes to the stream it is given
  // When not empty, every step is also rendered (Env::render, frame_size() pixels) and
  // written as frames_dir/ep<episode>_t<t>.png, t zero-padded to 4 digits (ep0_t0000.png is
  // the frame after reset); the directory is created if needed.
  std::string frames_dir;
  // When set, the frames it wants are also rendered and handed to it (not owned).
  FrameSink* frame_sink = nullptr;
  // Whether the CSV has the observation columns.
  bool write_observations = true;
  // When not empty, every observation (an image: shape (H, W, 3) or (H, W, 1) with values
  // 0..255) is written as obs_png_dir/ep<episode>_t<t>.png; the directory is created.
  std::string obs_png_dir;
};

struct EpisodeSummary {
  int steps = 0;
  double episode_return = 0.0;  // undiscounted sum of rewards
  bool terminated = false;
  bool truncated = false;
};

// Runs options.episodes episodes; each ends when a step returns terminated or truncated
// (or after options.max_steps steps).
// policy.begin_episode() is called before each episode's reset. Writes the header and rows
// to out_csv and returns one summary per episode. The step loop allocates nothing unless
// frames are written (libpng and the file names allocate). Throws std::invalid_argument on
// bad options (episodes < 1, max_steps < 1, env_id mismatch, a state of the wrong size,
// episode_seeds not one per episode, obs_png_dir for an environment whose observation is
// not an image), std::runtime_error when frames_dir cannot be created
// or a frame cannot be written, and lets the policy's std::runtime_error, the frame sink's
// exceptions and the environment's std::logic_error (no renderer) through.
std::vector<EpisodeSummary> run_rollout(const RolloutOptions& options, Env& env, Policy& policy,
                                        std::ostream& out_csv);
// The same without the CSV (evaluation wants only the summaries).
std::vector<EpisodeSummary> run_rollout(const RolloutOptions& options, Env& env, Policy& policy);

}  // namespace polyak
