// Observation and action wrappers for pixel environments, as Gymnasium 1.4.0 defines them
// (gymnasium/wrappers/transform_observation.py, stateful_observation.py), applied from the
// inside out in this order:
//
// - the CarRacing document's changes (issue 19; not Gymnasium's), CarRacing-v3 only, on
//   every frame: stall (N, speed, penalty): the episode ends (terminated) when the car's
//   speed |v| (m/s, of the hull) has stayed below `speed` for N frames in a row, with
//   `penalty` added to that frame's reward; grass p: p is subtracted from each frame's
//   reward while no wheel touches the road; pedal: a 2-dim action (steer, pedal), the pedal
//   > 0 the gas and < 0 the brake, i.e. (steer, max(pedal, 0), max(-pedal, 0)).
// - action_repeat k (frame skip; Gymnasium has none for these tasks, DrQ and PlaNet repeat):
//   each action is stepped k times, or until the episode ends; the rewards are summed and
//   the last observation returned. The time limit counts the wrapped steps: a 1000-step
//   environment with k = 4 ends after 250 (ceil(1000 / k)).
// - grayscale (GrayscaleObservation, keep_dim=False): an (H, W, 3) uint8 image becomes (H, W),
//   each pixel (0.2125 R + 0.7154 G + 0.0721 B) summed in that order in doubles and truncated
//   to uint8, as its numpy expression does.
// - resize (ResizeObservation((h, w))): an (H, W) or (H, W, C) uint8 image resampled to
//   (h, w[, C]) by area averaging, the rule of OpenCV's INTER_AREA that Gymnasium calls: each
//   output pixel the mean of the input it covers, partly covered pixels weighted by their
//   share, rounded to the nearest byte.
// - frame_stack k (FrameStackObservation(k), padding_type="reset"): the last k observations,
//   oldest first, as one of shape (k, ...); on reset the first observation fills all k.
//
// The wrapped spec is known without an environment (wrapped_spec, in the spec library: the
// replay shards and the config read it); wrap_env builds the wrappers around an environment.
// Wrapped environments allocate nothing per step.
#pragma once

#include <array>
#include <memory>
#include <optional>

#include <string>
#include <string_view>

#include "actor/envs/env.h"
#include "actor/envs/spec.h"
#include "common/config.h"

namespace polyak {

struct WrapperOptions {
  int stall_frames = 0;                     // >= 0; 0: no stall rule
  double stall_speed = 0;                   // > 0 with a stall rule
  double stall_penalty = 0;                 // added to the reward of the frame that ends it
  double grass_penalty = 0;                 // >= 0; 0: none
  bool pedal = false;
  int action_repeat = 1;                    // >= 1; 1: none
  bool grayscale = false;
  std::optional<std::array<int, 2>> resize = std::nullopt;  // (height, width), each >= 1
  int frame_stack = 1;                      // >= 1; 1: none
  bool car_changes() const { return stall_frames > 0 || grass_penalty != 0 || pedal; }
  bool any() const { return car_changes() || action_repeat > 1 || grayscale || resize || frame_stack > 1; }
};

// The spec of `inner` under the wrappers: id "<inner id>" plus what was applied, e.g.
// "CarRacing-v3+gray+resize84x84+stack4", the transformed observation space, the time limit
// in wrapped steps, the summed reward range. Throws std::invalid_argument naming the wrapper
// and what it needs when `inner` does not fit it (grayscale: a (H, W, 3) uint8 image; resize:
// a (H, W) or (H, W, C) uint8 image; counts below 1).
EnvSpec wrapped_spec(const EnvSpec& inner, const WrapperOptions& options);

// `env` inside the wrappers (itself when options.any() is false). Throws as wrapped_spec.
std::unique_ptr<Env> wrap_env(std::unique_ptr<Env> env, const WrapperOptions& options);

// A wrapped environment's id names its wrappers as wrapped_spec writes them,
// "<id>[+stallN_S_P][+grassP][+pedal][+repeatK][+gray][+resizeHxW][+stackK]" (numbers as
// the shortest text that reads back the same, e.g. "+stall100_0.5_-20"), so an id alone says
// what a policy observes:
// checkpoints record it, and `polyak rollout --env` takes one. parse_wrapped_id is the
// inverse of that naming; it throws std::invalid_argument naming the part it does not read.
struct WrappedId {
  std::string inner;  // the registry's id
  WrapperOptions options;
};
WrappedId parse_wrapped_id(std::string_view id);

// The spec of a plain or wrapped id. Throws std::invalid_argument for an unknown inner id, a
// wrapper that does not fit, or an id not written as wrapped_spec writes it.
EnvSpec wrapped_env_spec(std::string_view id);

// make_env for a plain or wrapped id. Throws as wrapped_env_spec.
std::unique_ptr<Env> make_wrapped_env(std::string_view id);

// The environment a run steps: run.env inside the [wrappers] of its config.
WrapperOptions wrapper_options(const RunConfig& config);
EnvSpec run_env_spec(const RunConfig& config);  // throws as wrapped_spec
std::unique_ptr<Env> make_run_env(const RunConfig& config);

}  // namespace polyak
