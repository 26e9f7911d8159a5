# Transitions as they travel from actors to replay shards and from shards to the learner.
@0xfe24cbd11ec3b1d1;

using Cxx = import "/capnp/c++.capnp";
$Cxx.namespace("polyak::proto");

# A batch of N transitions in structure-of-arrays layout. Every per-transition array is
# transition-major: element [i * dim + j] is component j of transition i.
struct TransitionBatch {
  actorId @0 :UInt32;                 # id of the actor that produced the batch (0-based)
  sequence @1 :UInt64;                # per (actor, shard) batch sequence number, from 0, +1 per batch
  count @2 :UInt32;                   # N, the number of transitions in this batch
  obsDim @3 :UInt32;                  # observation components per transition
  actionDim @4 :UInt32;               # action components per transition
  observations @5 :List(Float32);     # N*obsDim: observation s_t, environment units
  actions @6 :List(Float32);          # N*actionDim: action a_t, normalised to [-1, 1]
  rewards @7 :List(Float32);          # N: reward r_t (n-step: sum of discounted rewards)
  discounts @8 :List(Float32);        # N: bootstrap multiplier in [0, 1]: gamma^n, or 0 when terminated
  nextObservations @9 :List(Float32); # N*obsDim: observation s_{t+n} to bootstrap from
  terminated @10 :List(Bool);         # N: s_{t+n} is terminal (the MDP ended; no bootstrap)
  truncated @11 :List(Bool);          # N: the episode was cut after this step (time limit; bootstrap)
  writerIncarnation @12 :UInt64;      # random per actor process: a restarted actor's batches
                                      # are told from its predecessor's (see ReplayRequest.hello)
  # Image observations (uint8) travel as frames, each distinct frame of the batch once: an
  # observation is a stack of obsDim / frameBytes frames, oldest first, and the
  # observations and nextObservations lists above are empty.
  frameBytes @13 :UInt32;             # bytes of one frame; 0: float observations
  frames @14 :Data;                   # M*frameBytes: the batch's distinct frames
  observationFrames @15 :List(UInt32);     # N*stack: s_t's frames, indices into frames
  nextObservationFrames @16 :List(UInt32); # N*stack: s_{t+n}'s frames
  framesZstd @17 :Bool;               # frames holds the M frames as one zstd frame (inserts
                                      # only: replay.compress_frames; sample replies never)
}
