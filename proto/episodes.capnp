# Finished episodes, reported by actors to the learner (ZeroMQ PUSH -> PULL).
@0x9862b3218e0388e1;

using Cxx = import "/capnp/c++.capnp";
$Cxx.namespace("polyak::proto");

struct EpisodeReport {
  actorId @0 :UInt32;                 # reporting actor (0-based)
  envSteps @1 :UInt64;                # environment steps this actor has taken so far
  episodeReturn @2 :Float64;          # undiscounted sum of rewards of the episode
  length @3 :UInt32;                  # steps in the episode
  policyVersion @4 :UInt64;           # version of the weights in use when the episode ended
  terminated @5 :Bool;                # ended by a terminal state (false: truncated)
  blockedSeconds @6 :Float64;         # seconds this actor has waited for replay so far (full
                                      # windows of unacknowledged inserts: rate limiter, slow shards)
}
