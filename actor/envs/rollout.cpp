#include "actor/envs/rollout.h"

#include <algorithm>
#include <charconv>
#include <cstdio>
#include <filesystem>
#include <memory>
#include <stdexcept>
#include <string>
#include <system_error>

#include "actor/render/canvas.h"

namespace polyak {
namespace {

// Builds one CSV row in a string whose capacity is reserved up front, so that writing a
// step allocates nothing. Without a stream (evaluation) it does nothing.
class RowWriter {
 public:
  RowWriter(std::ostream* out, int columns) : out_(out) {
    if (out_) line_.reserve(static_cast<std::size_t>(columns) * kMaxChars + 1);
  }

  // Shortest representation that parses back to the same value (float, double or integer).
  template <typename T>
  void number(T value) {
    if (!out_) return;
    separator();
    char text[kMaxChars];
    const auto [end, ec] = std::to_chars(text, text + kMaxChars, value);
    if (ec != std::errc()) throw std::logic_error("rollout: number too long for a CSV cell");
    line_.append(text, end);
  }
  void empty() {
    if (out_) separator();
  }
  void end_row() {
    if (!out_) return;
    line_ += '\n';
    out_->write(line_.data(), static_cast<std::streamsize>(line_.size()));
    line_.clear();  // keeps the capacity
    first_ = true;
  }

 private:
  void separator() {
    if (!first_) line_ += ',';
    first_ = false;
  }

  static constexpr int kMaxChars = 32;  // a double needs at most 24, plus the separator
  std::ostream* out_;
  std::string line_;
  bool first_ = true;
};

void write_header(std::ostream& out, int obs_columns, int action_dim) {
  out << "episode,t";
  for (int i = 0; i < obs_columns; ++i) out << ",obs_" << i;
  for (int i = 0; i < action_dim; ++i) out << ",action_" << i;
  out << ",reward,terminated,truncated\n";
}

// Renders the environment once per step that anyone wants, writes it as
// frames_dir/ep<episode>_t<t>.png and hands it to the sink; idle with neither.
class FrameWriter {
 public:
  FrameWriter(const std::string& dir, FrameSink* sink, const Env& env) : dir_(dir), sink_(sink) {
    if (!dir_.empty()) {
      std::error_code ec;
      std::filesystem::create_directories(dir_, ec);
      if (ec || !std::filesystem::is_directory(dir_)) {
        throw std::runtime_error("rollout: cannot create the frames directory " + dir_ + ": " +
                                 (ec ? ec.message() : "not a directory"));
      }
    }
    if (dir_.empty() && !sink_) return;
    const auto [width, height] = env.frame_size();
    canvas_ = std::make_unique<Canvas>(width, height);
  }

  void write(const Env& env, int episode, int t) {
    if (!canvas_) return;
    const bool to_sink = sink_ && sink_->wants(episode, t);
    if (dir_.empty() && !to_sink) return;
    env.render(*canvas_);
    if (to_sink) sink_->add(*canvas_, episode, t);
    if (dir_.empty()) return;
    char name[64];
    std::snprintf(name, sizeof name, "/ep%d_t%04d.png", episode, t);
    write_png(*canvas_, dir_ + name);
  }

 private:
  std::string dir_;
  FrameSink* sink_;
  std::unique_ptr<Canvas> canvas_;
};

// Writes image observations as obs_png_dir/ep<episode>_t<t>.png; idle without a directory.
class ObservationPngWriter {
 public:
  ObservationPngWriter(const std::string& dir, const Space& space) : dir_(dir) {
    if (dir_.empty()) return;
    const std::vector<int>& shape = space.shape;
    const bool grey = shape.size() == 2 || (shape.size() == 3 && shape[2] == 1);
    if (space.is_discrete() || !(grey || (shape.size() == 3 && shape[2] == 3))) {
      throw std::invalid_argument("rollout: --obs-png needs an image observation, shape (height, width), (height, width, 1) "
                                  "or (height, width, 3); this environment observes " + space.describe());
    }
    channels_ = grey ? 1 : 3;
    std::error_code ec;
    std::filesystem::create_directories(dir_, ec);
    if (ec || !std::filesystem::is_directory(dir_)) {
      throw std::runtime_error("rollout: cannot create the observation directory " + dir_ + ": " +
                               (ec ? ec.message() : "not a directory"));
    }
    canvas_ = std::make_unique<Canvas>(shape[1], shape[0]);
    rgb_.resize(static_cast<std::size_t>(shape[0] * shape[1] * 3));
  }

  void write(std::span<const float> obs, int episode, int t) {
    if (!canvas_) return;
    for (std::size_t p = 0; p < rgb_.size() / 3; ++p) {
      for (std::size_t c = 0; c < 3; ++c) {
        const float v = obs[p * static_cast<std::size_t>(channels_) + (channels_ == 3 ? c : 0)];
        rgb_[p * 3 + c] = static_cast<uint8_t>(std::clamp(v, 0.0f, 255.0f));
      }
    }
    canvas_->set_pixels(rgb_);
    char name[64];
    std::snprintf(name, sizeof name, "/ep%d_t%04d.png", episode, t);
    write_png(*canvas_, dir_ + name);
  }

 private:
  std::string dir_;
  int channels_ = 3;
  std::unique_ptr<Canvas> canvas_;
  std::vector<uint8_t> rgb_;
};

void check_options(const RolloutOptions& options, const Env& env) {
  if (options.episodes < 1) {
    throw std::invalid_argument("rollout: episodes must be >= 1, got " +
                                std::to_string(options.episodes));
  }
  if (options.max_steps && *options.max_steps < 1) {
    throw std::invalid_argument("rollout: max_steps must be >= 1, got " +
                                std::to_string(*options.max_steps));
  }
  if (!options.env_id.empty() && options.env_id != env.id()) {
    throw std::invalid_argument("rollout: options name environment '" + options.env_id +
                                "' but the environment is '" + env.id() + "'");
  }
  if (!options.episode_seeds.empty() && int(options.episode_seeds.size()) != options.episodes) {
    throw std::invalid_argument("rollout: " + std::to_string(options.episode_seeds.size()) + " episode seeds for " +
                                std::to_string(options.episodes) + " episodes");
  }
}

std::vector<EpisodeSummary> rollout(const RolloutOptions& options, Env& env, Policy& policy,
                                    std::ostream* out_csv) {
  check_options(options, env);
  const int obs_dim = env.observation_space().size();
  const int action_dim = env.action_space().size();

  std::vector<float> obs(static_cast<std::size_t>(obs_dim));
  std::vector<float> action(static_cast<std::size_t>(action_dim));
  std::vector<EpisodeSummary> summaries;
  summaries.reserve(static_cast<std::size_t>(options.episodes));
  const int obs_columns = options.write_observations ? obs_dim : 0;
  RowWriter row(out_csv, 2 + obs_columns + action_dim + 3);
  FrameWriter frames(options.frames_dir, options.frame_sink, env);
  ObservationPngWriter obs_pngs(options.obs_png_dir, env.observation_space());

  if (out_csv) write_header(*out_csv, obs_columns, action_dim);
  for (int episode = 0; episode < options.episodes; ++episode) {
    policy.begin_episode();
    if (options.state) {
      env.set_state(*options.state, obs);
    } else if (!options.episode_seeds.empty()) {
      env.reset(options.episode_seeds[size_t(episode)], obs);
    } else {
      env.reset(episode == 0 ? std::optional<uint64_t>(options.seed) : std::nullopt, obs);
    }
    row.number(episode);
    row.number(0);
    if (options.write_observations) {
      for (float v : obs) row.number(v);
    }
    for (int i = 0; i < action_dim; ++i) row.empty();
    row.empty();  // reward
    row.number(0);
    row.number(0);
    row.end_row();
    frames.write(env, episode, 0);
    obs_pngs.write(obs, episode, 0);

    // The step loop: no allocation (unless writing frames).
    EpisodeSummary summary;
    for (int t = 1;; ++t) {
      policy.act(obs, action);
      const StepResult result = env.step(action, obs);
      summary.steps = t;
      summary.episode_return += result.reward;
      row.number(episode);
      row.number(t);
      if (options.write_observations) {
        for (float v : obs) row.number(v);
      }
      for (float v : action) row.number(v);
      row.number(result.reward);
      row.number(result.terminated ? 1 : 0);
      row.number(result.truncated ? 1 : 0);
      row.end_row();
      frames.write(env, episode, t);
      obs_pngs.write(obs, episode, t);
      if (result.terminated || result.truncated || t == options.max_steps) {
        summary.terminated = result.terminated;
        summary.truncated = result.truncated;
        break;
      }
    }
    summaries.push_back(summary);
    if (out_csv && !*out_csv) throw std::runtime_error("rollout: writing the CSV failed");
  }
  return summaries;
}

}  // namespace

std::vector<EpisodeSummary> run_rollout(const RolloutOptions& options, Env& env, Policy& policy,
                                        std::ostream& out_csv) {
  return rollout(options, env, policy, &out_csv);
}

std::vector<EpisodeSummary> run_rollout(const RolloutOptions& options, Env& env, Policy& policy) {
  return rollout(options, env, policy, nullptr);
}

}  // namespace polyak
