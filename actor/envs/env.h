// The environment interface, with Gymnasium's semantics: reset(seed) -> observation;
// step(action) -> observation, reward, terminated, truncated. Time limits are part of
// the environment and end an episode with truncated = true (never terminated).
#pragma once

#include <array>
#include <cstdint>
#include <memory>
#include <optional>
#include <span>
#include <string>
#include <string_view>
#include <vector>

#include "actor/envs/spec.h"
#include "common/space.h"

namespace polyak {

class Canvas;

struct StepResult {
  double reward = 0.0;
  bool terminated = false;  // a terminal state of the MDP: do not bootstrap
  bool truncated = false;   // the episode was cut (time limit): bootstrap from next obs
};

// One environment instance. Not thread-safe; values of observations are written into
// caller-owned spans of observation_space().size() floats, so stepping allocates nothing.
class Env {
 public:
  virtual ~Env() = default;

  // What the environment is: id, spaces, time limit (actor/envs/spec.h). The spec is the
  // registry's, so spaces are declared once and read without an instance.
  virtual const EnvSpec& spec() const = 0;
  const std::string& id() const { return spec().id; }
  const Space& observation_space() const { return spec().observation; }
  const Space& action_space() const { return spec().action; }
  int max_episode_steps() const { return spec().max_episode_steps; }

  // Starts an episode. With a seed, the environment's RNG is reseeded (Gymnasium:
  // reset(seed=s)); without, it continues its stream.
  virtual void reset(std::optional<uint64_t> seed, std::span<float> obs) = 0;

  // Applies an action of action_space().size() values. Actions outside the bounds are
  // handled exactly as Gymnasium's environment handles them (usually clipped).
  virtual StepResult step(std::span<const float> action, std::span<float> obs) = 0;

  // Image environments (observation_space().dtype is uint8): reset and step writing the
  // observation as its bytes, row-major, which the float overloads write as floats 0..255;
  // the conversion belongs to the network, not to every environment step. Others throw
  // std::logic_error naming their observation space.
  virtual void reset_bytes(std::optional<uint64_t> seed, std::span<uint8_t> obs);
  virtual StepResult step_bytes(std::span<const float> action, std::span<uint8_t> obs);

  // Sets the physical state directly (for comparison with Gymnasium step by step), starts a
  // new episode at that state and writes its observation. Throws std::invalid_argument on
  // a wrong number of values, naming the expected state variables.
  virtual void set_state(std::span<const double> state, std::span<float> obs) = 0;
  // Names of the physical state variables accepted by set_state.
  virtual std::vector<std::string> state_names() const = 0;

  // Size of a rendered frame in pixels (Gymnasium's render size for the environment).
  virtual std::array<int, 2> frame_size() const { return {600, 400}; }
  // Frames per second of a video of it: Gymnasium's metadata["render_fps"] (30 where an
  // environment has none).
  virtual int render_fps() const { return 30; }
  // Draws the current state onto `canvas` (frame_size() pixels), without any display.
  // Throws std::logic_error for an environment without a renderer.
  virtual void render(Canvas& canvas) const;
};

// Throws std::invalid_argument "<env_id>: <what> has <got> values, expected <expected>" unless
// they are equal: the environments' check of the spans they are handed.
void check_span_size(std::string_view env_id, const char* what, std::size_t got, std::size_t expected);

}  // namespace polyak
