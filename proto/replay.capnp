# The replay shard protocol: actors insert, the learner samples, anyone asks for stats.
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
  }
}

struct SampleRequest {
  requestId @0 :UInt64;               # chosen by the client, echoed in the reply
  batchSize @1 :UInt32;               # transitions to draw (uniformly, with replacement)
}

struct ReplayReply {
  union {
    insertAck @0 :InsertAck;
    sample @1 :SampleReply;
    stats @2 :ReplayStats;
    error @3 :ErrorReply;
  }
}

struct InsertAck {
  actorId @0 :UInt32;                 # echoed from the insert
  sequence @1 :UInt64;                # echoed from the insert: this batch is stored
  shardInserts @2 :UInt64;            # transitions inserted into this shard so far
}

struct SampleReply {
  requestId @0 :UInt64;               # echoed from the request
  batch @1 :TransitionBatch;          # the drawn transitions (actorId and sequence are 0)
  shardInserts @2 :UInt64;            # transitions inserted into this shard so far
  shardSize @3 :UInt64;               # transitions stored in this shard now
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
  memoryBytes @14 :UInt64;            # bytes of transition storage allocated
}

struct ErrorReply {
  reason @0 :Text;                    # human-readable: what was wrong and what is allowed
  requestKind @1 :Text;               # "insert", "sample", "stats" or "unknown" (undecodable)
  actorId @2 :UInt32;                 # for inserts: echoed when it could be read, else 0
  sequence @3 :UInt64;                # for inserts: echoed when it could be read, else 0
  requestId @4 :UInt64;               # for samples: echoed when it could be read, else 0
}
