#include "learner/run_eval.h"

#include <filesystem>
#include <memory>
#include <stdexcept>

#include "actor/envs/wrappers.h"
#include "actor/render/gif.h"
#include "common/config.h"
#include "learner/checkpoint.h"

namespace polyak::learner {
namespace {
namespace fs = std::filesystem;

// Every k-th frame of the first episode, into a GIF.
class FirstEpisodeVideo : public FrameSink {
 public:
  FirstEpisodeVideo(GifWriter& gif, int every) : gif_(gif), every_(every) {}
  bool wants(int episode, int t) const override { return episode == 0 && t % every_ == 0; }
  void add(const Canvas& frame, int, int) override { gif_.add_frame(frame); }

 private:
  GifWriter& gif_;
  int every_;
};

// The run's checkpoint: the newest that verifies (as `polyak train --resume` takes it).
std::string find_checkpoint(const fs::path& run_dir) {
  const std::string newest = newest_checkpoint(run_dir.string());
  if (!newest.empty()) return newest;
  const fs::path link = run_dir / "checkpoint";
  if (fs::exists(link)) {
    load_policy(link.string());  // none verifies: its own error says why (corrupt, torn, ...)
    throw std::runtime_error(link.string() + " does not verify");
  }
  throw std::invalid_argument("no checkpoint in " + run_dir.string() + " (expected " + link.string() +
                              "; did the run's learner write one yet?)");
}

}  // namespace

RunEval evaluate_run(const RunEvalOptions& options) {
  const fs::path run_dir = options.run_dir;
  if (!fs::is_directory(run_dir)) throw std::invalid_argument("no run directory " + options.run_dir);
  const fs::path config_path = run_dir / "config.toml";
  if (!fs::is_regular_file(config_path)) {
    throw std::invalid_argument(options.run_dir + " is not a run directory: no " + config_path.string());
  }
  if (options.episodes < 0) throw std::invalid_argument("eval: episodes must be >= 1");
  if (options.video_every < 1) throw std::invalid_argument("eval: --video-every must be >= 1");
  const RunConfig config = load_config(config_path.string());

  RunEval result;
  result.env_id = run_env_spec(config).id;  // with the run's wrappers
  if (options.best) {
    const auto best = best_checkpoint(run_dir.string());  // a corrupt one: its error names the file
    if (!best) {
      throw std::invalid_argument("no best checkpoint in " + options.run_dir + " (expected " + (run_dir / "best").string() +
                                  ": the learner keeps one from the first evaluation on, with learner.checkpoint_every > 0)");
    }
    result.checkpoint = best->dir;
  } else {
    result.checkpoint = find_checkpoint(run_dir);
  }
  auto env = make_run_env(config);
  auto policy = load_policy(result.checkpoint);
  if (policy->network().input_size() != env->observation_space().size() ||
      policy->action_space().size() != env->action_space().size()) {
    throw std::runtime_error("checkpoint " + result.checkpoint + " is not for " + result.env_id + " (the env of " +
                             config_path.string() + ")");
  }

  const int per_seed = options.episodes > 0 ? options.episodes : config.eval.episodes;
  RolloutOptions rollout;
  rollout.env_id = result.env_id;
  rollout.max_steps = options.max_steps;
  for (int i = 0; options.seeds.empty() && i < per_seed; ++i) {
    rollout.episode_seeds.push_back(fresh_eval_episode_seed(config.run.seed, i));
    result.episodes.push_back({std::nullopt, i, {}});
  }
  for (uint64_t s : options.seeds) {
    for (int i = 0; i < per_seed; ++i) {
      rollout.episode_seeds.push_back(eval_episode_seed(s, i));
      result.episodes.push_back({s, i, {}});
    }
  }
  rollout.episodes = int(rollout.episode_seeds.size());

  std::unique_ptr<GifWriter> gif;
  std::unique_ptr<FirstEpisodeVideo> video;
  result.video_fps = env->render_fps();
  if (!options.video_path.empty()) {
    const auto [width, height] = env->frame_size();
    gif = std::make_unique<GifWriter>(options.video_path, width, height,
                                      double(options.video_every) / result.video_fps);
    video = std::make_unique<FirstEpisodeVideo>(*gif, options.video_every);
    rollout.frame_sink = video.get();
  }

  const auto summaries = run_rollout(rollout, *env, *policy);
  std::vector<double> returns;
  for (size_t e = 0; e < summaries.size(); ++e) {
    result.episodes[e].summary = summaries[e];
    returns.push_back(summaries[e].episode_return);
  }
  result.returns = summarise_returns(std::move(returns));
  if (gif) {
    gif->finish();
    result.video_frames = gif->frames();
  }
  return result;
}

}  // namespace polyak::learner
