# The replay shard protocol: actors insert, the learner samples and updates priorities,
# anyone asks for stats.
# Transport: the shard binds a ZeroMQ ROUTER; clients connect DEALER sockets and send one
# single-frame ReplayRequest per message; every request gets exactly one ReplayReply
# (possibly late: the rate limiter may hold inserts and samples back).
@0xcac4b698c09aba58;

using Cxx = import "/capnp/c++.capnp";
$Cxx.namespace("polyak::proto");

using import "transitions.capnp".TransitionBatch;

struct ReplayRequest {
  union {
    insert @0 :TransitionBatch;       # store these transitions; answered with insertAck
    sample @1 :SampleRequest;         # draw a batch; answered with sample
    stats @2 :Void;                   # answered with stats
    updatePriorities @3 :PriorityUpdate;  # answered with priorityAck
    hello @4 :Hello;                  # answered with welcome
  }
}

# An actor process (re)starting: it takes over its actor id's stream on this shard. Inserts
# still arriving from a predecessor with another incarnation are refused from now on.
struct Hello {
  actorId @0 :UInt32;
  writerIncarnation @1 :UInt64;       # as its inserts will carry
}

struct Welcome {
  actorId @0 :UInt32;
  nextSequence @1 :UInt64;            # the sequence its next insert must carry
  transitions @2 :UInt64;             # transitions of this actor id stored here so far (so a
                                      # restarted actor continues its budget)
}

# New priorities for sampled items, identified by the keys a sample reply carried.
struct PriorityUpdate {
  keys @0 :List(UInt64);              # item keys from SampleReply.keys
  priorities @1 :List(Float64);       # one per key: finite and >= 0 (e.g. |TD error| + eps)
}

struct PriorityAck {
  updated @0 :UInt32;                 # keys whose item was still stored and got its priority
  stale @1 :UInt32;                   # keys whose item had been evicted since (ignored)
}

struct SampleRequest {
  requestId @0 :UInt64;               # chosen by the client, echoed in the reply
  batchSize @1 :UInt32;               # transitions to draw (with replacement, by the shard's selector);
                                      # 0 is allowed with a limiterCost (a batch drew nothing here)
  limiterCost @2 :Float64;            # samples charged to the shard's rate limiter; 0: batchSize.
                                      # The learner charges each shard its share of inserts, so
                                      # the shards' limiters agree however a batch is split
}

struct ReplayReply {
  union {
    insertAck @0 :InsertAck;
    sample @1 :SampleReply;
    stats @2 :ReplayStats;
    error @3 :ErrorReply;
    priorityAck @4 :PriorityAck;
    resend @5 :ResendRequest;
    welcome @6 :Welcome;
  }
}

# The shard expected an earlier sequence from this actor than the insert carried: the
# batches from `fromSequence` on never arrived (lost with a previous incarnation of the
# shard, or in transit). The insert that caused this was dropped; resend from there.
struct ResendRequest {
  actorId @0 :UInt32;
  fromSequence @1 :UInt64;
}

struct InsertAck {
  actorId @0 :UInt32;                 # echoed from the insert
  sequence @1 :UInt64;                # echoed from the insert: this batch is stored (and
                                      # durable, when the shard keeps a journal)
  shardInserts @2 :UInt64;            # transitions inserted into this shard so far
  duplicate @3 :Bool;                 # the batch had been stored before (a resend)
}

struct SampleReply {
  requestId @0 :UInt64;               # echoed from the request
  batch @1 :TransitionBatch;          # the drawn transitions (actorId and sequence are 0)
  shardInserts @2 :UInt64;            # transitions inserted into this shard so far
  shardSize @3 :UInt64;               # transitions stored in this shard now
  keys @4 :List(UInt64);              # per drawn item: its key (the shard's insert index),
                                      # for priority updates
  probabilities @5 :List(Float64);    # per drawn item: the chance one draw picks it here
                                      # (uniform: 1/size; prioritized: weight/mass)
  shardMass @6 :Float64;              # total selection weight: size (uniform) or the sum of
                                      # priority^alpha (prioritized)
  incarnation @7 :UInt64;             # as in ReplayStats: a new one means earlier requests died
  sampleCredit @8 :Float64;           # samples the shard's rate limiter lets through before its
                                      # sample side waits, after this one (may be < 0; +inf: off)
  minWeight @9 :Float64;              # the smallest selection weight of a stored item (uniform:
                                      # 1; prioritized: the least priority^alpha), so the least
                                      # likely item's chance here is minWeight / shardMass
}

struct ReplayStats {
  shardIndex @0 :UInt32;              # which shard answered
  size @1 :UInt64;                    # transitions stored now
  capacity @2 :UInt64;                # maximum transitions stored (FIFO eviction beyond)
  inserts @3 :UInt64;                 # transitions inserted since start
  samples @4 :UInt64;                 # transitions sampled since start
  insertBatches @5 :UInt64;           # insert messages accepted
  sampleBatches @6 :UInt64;           # sample requests answered
  rejected @7 :UInt64;                # messages answered with an error (malformed, wrong dims, ...)
  insertBlockedSeconds @8 :Float64;   # total time inserts waited on the rate limiter, seconds
  sampleBlockedSeconds @9 :Float64;   # total time samples waited on the rate limiter, seconds
  pendingInserts @10 :UInt32;         # insert messages waiting on the rate limiter now
  pendingSamples @11 :UInt32;         # sample requests waiting on the rate limiter now
  uptimeSeconds @12 :Float64;         # seconds since the shard started
  duplicates @13 :UInt64;             # insert messages already received (acknowledged, not stored)
  memoryBytes @14 :UInt64;            # bytes allocated: table, selector, parked inserts and
                                      # samples, delivery streams (not ZeroMQ's queues)
  selector @15 :Text;                 # "uniform" or "prioritized"
  mass @16 :Float64;                  # total selection weight (see SampleReply.shardMass)
  priorityUpdates @17 :UInt64;        # item priorities updated
  staleUpdates @18 :UInt64;           # priority updates for items already evicted
  durable @19 :Bool;                  # inserts are journaled before they are acknowledged
  journalBytes @20 :UInt64;           # bytes appended to the journal since start
  commits @21 :UInt64;                # journal group commits (fdatasync) since start
  commitSeconds @22 :Float64;         # total time spent in group commits, seconds
  snapshots @23 :UInt64;              # snapshots completed since start
  snapshotPauseSeconds @24 :Float64;  # longest pause of the serving loop to start a snapshot
  recoveredItems @25 :UInt64;         # transitions restored from disk at start-up
  resendRequests @26 :UInt64;         # inserts that arrived ahead of their stream (answered resend)
  incarnation @27 :UInt64;            # random per shard process: changes when the shard restarts
  refusedClients @28 :UInt64;         # CURVE or run secret: connections refused (unknown key, wrong secret, bad handshake)
  refusedSamples @29 :UInt64;         # sample requests refused: their peer's or the shard's bound
                                      # on parked samples reached (also counted in rejected)
  expiredSamples @30 :UInt64;         # parked sample requests dropped after the timeout (answered
                                      # with a retryable error; a peer that went away never reads it)
  resentWhileParked @31 :UInt64;      # insert messages resent while their first copy was parked on
                                      # the rate limiter (not duplicates: nothing stored was resent)
  samplePeers @32 :UInt32;            # routing identities with sample requests parked now
  rejectedValues @33 :UInt64;         # of rejected: inserts with a reward or observation beyond the
                                      # shard's bounds (replay.max_abs_reward, replay.max_abs_obs)
  refusedTakeovers @34 :UInt64;       # hellos and inserts refused: the actor's stream belongs to another client
  sampleCredit @35 :Float64;          # as in SampleReply
  unansweredRefusals @36 :UInt64;     # refusals not answered: their peer had used up its replies
                                      # (a few, then one a second: replay/refusal_replies.h)
  framesInUse @37 :UInt64;            # image observations: frames the stored transitions use
                                      # (each kept once; 0 for float observations)
  frameCapacity @38 :UInt64;          # image observations: frames the shard keeps at most (when
                                      # they run out, the oldest transitions go before `capacity`)
}

struct ErrorReply {
  reason @0 :Text;                    # human-readable: what was wrong and what is allowed
  requestKind @1 :Text;               # "insert", "sample", "stats", "priorities", "hello", "unknown"
  actorId @2 :UInt32;                 # for inserts: echoed when it could be read, else 0
  sequence @3 :UInt64;                # for inserts: echoed when it could be read, else 0
  requestId @4 :UInt64;               # for samples: echoed when it could be read, else 0
  retryable @5 :Bool;                 # the request was fine but could not wait (a parked sample
                                      # expired, or the shard's bound on parked samples was
                                      # reached): asking again later may succeed
}
