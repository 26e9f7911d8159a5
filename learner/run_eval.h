// `polyak eval`: the deterministic policy of a run's checkpoint (no exploration noise) over
// fresh episodes, optionally with a GIF of the first one. The episodes are run by
// run_rollout (actor/rollout.h), so they are the ones `polyak rollout --policy` runs.
//
// Seeding. By default the episodes are fresh: episode i resets with
// fresh_eval_episode_seed(run.seed, i), a stream no evaluation of the learner draws from, so
// a checkpoint picked on the run's evaluations (RUN/best) is not scored on the starts it was
// picked on. With seed s given, episode i resets as the learner's evaluator does
// (learner/evaluator.h), with eval_episode_seed(s, i): the run's own run.seed gives the
// starts of every evaluation in eval.csv (the returns can still differ from a row there in
// the last digits: the learner evaluates all episodes in one batched forward pass, and the
// batch size changes the order of the sums).
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "actor/envs/rollout.h"
#include "learner/evaluator.h"

namespace polyak::learner {

struct RunEvalOptions {
  std::string run_dir;            // holds config.toml and checkpoint (deploy/launcher.h)
  std::vector<uint64_t> seeds;    // empty: fresh episodes (see above)
  int episodes = 0;               // per seed; 0: the run's eval.episodes
  std::optional<int> max_steps;   // cut episodes earlier than the time limit
  std::string video_path;         // not empty: the first episode as an animated GIF
  int video_every = 1;            // keep every k-th frame of the video (t = 0, k, 2k, ...)
  bool best = false;              // RUN/best (the best evaluation's checkpoint) instead of the newest
};

struct EvaluatedEpisode {
  std::optional<uint64_t> seed;  // the --seed it belongs to; none: a fresh episode
  int index = 0;      // episode number within that seed
  EpisodeSummary summary;
};

struct RunEval {
  std::string checkpoint;  // the directory the policy came from
  std::string env_id;
  std::vector<EvaluatedEpisode> episodes;  // seed by seed, in order
  EvalResult returns;                      // mean and population std over all episodes
  int video_frames = 0;                    // frames in the GIF: floor(steps / video_every) + 1
  int video_fps = 0;                       // the environment's render_fps
};

// Throws std::invalid_argument when the run directory, its config.toml or any checkpoint
// is missing or an option is out of range (the command line named no run to evaluate:
// exit 2), ConfigError for a bad config.toml, and std::runtime_error when the checkpoint
// is corrupt, is for another environment, or the video cannot be written (exit 1). Every
// message names the file.
RunEval evaluate_run(const RunEvalOptions& options);

}  // namespace polyak::learner
