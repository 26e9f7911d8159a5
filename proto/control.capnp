# What the learner broadcasts to every actor (ZeroMQ PUB -> SUB, one frame per message):
# new weights, heartbeats and the order to stop.
@0xbb9ca50e2da5d9ad;

using Cxx = import "/capnp/c++.capnp";
$Cxx.namespace("polyak::proto");

using import "weights.capnp".PolicyWeights;

struct Heartbeat {
  sender @0 :Text;                    # role and index, e.g. "learner"
  unixNanos @1 :Int64;                # sender's wall clock, nanoseconds since the Unix epoch
}

struct Shutdown {
  reason @0 :Text;                    # why the run ends, e.g. "training finished"
}

struct Broadcast {
  union {
    weights @0 :PolicyWeights;        # newest policy: replace the local copy
    heartbeat @1 :Heartbeat;          # the learner is alive
    shutdown @2 :Shutdown;            # stop acting and exit cleanly
  }
}
