// The actor's n-step returns: turns the environment's one-step transitions into the n-step
// transitions the learner trains on (proto/transitions.capnp):
//   (s_t, a_t, R = sum_{k<m} gamma^k r_{t+k}, gamma^m or 0, s_{t+m}, terminated, truncated)
// with m = n in mid-episode. When an episode ends every pending transition is emitted with
// m = the steps left to the end: a terminal s_{t+m} gets discount 0 (nothing to bootstrap
// from), a time-limit cut keeps gamma^m and bootstraps from the last observation. With
// n = 1 this is the one-step transition exactly: (s, a, r, gamma or 0, s', flags).
#pragma once

#include <span>
#include <vector>

#include "replay/table.h"

namespace polyak {

// Holds the pending steps of the current episode in a ring buffer of n steps allocated at
// construction; add() and clear() allocate nothing. Returns are summed in double and
// handed out as float. A value: copies are independent. Not thread-safe: one per actor.
class NStepAccumulator {
 public:
  // Throws std::invalid_argument naming the value unless n >= 1, 0 <= gamma <= 1,
  // obs_dim >= 1 and action_dim >= 1.
  NStepAccumulator(int n, double gamma, int obs_dim, int action_dim);

  // Records one environment step (obs, action) -> (reward, next_obs, terminated, truncated)
  // of the current episode and calls emit(const replay::TransitionView&) for every n-step
  // transition it completes, oldest first: one in mid-episode once n steps are pending,
  // all pending ones when the step ends the episode (terminated or truncated), after which
  // the accumulator is empty and the next add() starts a new episode. Both flags are passed
  // through as given; terminated decides the discount (0) when both are set.
  //
  // obs and action are copied; the caller may reuse its buffers. The view emit receives
  // points into this object and into next_obs: valid only during the call. Throws
  // std::invalid_argument, before recording anything, on a span of the wrong size. If emit
  // throws, the step is recorded and the transitions not yet emitted stay pending (call
  // clear() before starting another episode).
  template <class Emit>
  void add(std::span<const float> obs, std::span<const float> action, double reward,
           std::span<const float> next_obs, bool terminated, bool truncated, Emit&& emit) {
    push(obs, action, reward, next_obs);
    if (!terminated && !truncated) {
      if (count_ == n_) {
        const replay::TransitionView t = oldest(next_obs, false, false);
        emit(t);
        pop();
      }
      return;
    }
    while (count_ > 0) {
      const replay::TransitionView t = oldest(next_obs, terminated, truncated);
      emit(t);
      pop();
    }
  }

  // Drops the pending steps without emitting them (an episode abandoned at shutdown).
  void clear() { head_ = count_ = 0; }

  // Steps recorded whose transition has not been emitted yet: < n between calls.
  int pending() const { return count_; }
  int n() const { return n_; }
  double gamma() const { return gamma_; }

 private:
  // Checks the sizes and copies the step into the slot after the newest.
  void push(std::span<const float> obs, std::span<const float> action, double reward,
            std::span<const float> next_obs);
  // The transition of the oldest pending step with m = count_, bootstrapping from next_obs.
  replay::TransitionView oldest(std::span<const float> next_obs, bool terminated,
                                bool truncated) const;
  void pop();

  int n_;
  double gamma_;
  int obs_dim_;
  int action_dim_;
  std::vector<double> gamma_pow_;  // gamma^0 .. gamma^n, by repeated multiplication
  std::vector<float> obs_;         // n slots of obs_dim
  std::vector<float> actions_;     // n slots of action_dim
  std::vector<double> rewards_;    // n slots
  int head_ = 0;                   // slot of the oldest pending step
  int count_ = 0;                  // pending steps, 0..n
};

}  // namespace polyak
