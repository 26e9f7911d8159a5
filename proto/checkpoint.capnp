# A learner checkpoint: everything needed to resume training or to run the policy.
@0xf4314e582616b1f2;

using Cxx = import "/capnp/c++.capnp";
$Cxx.namespace("polyak::proto");

using import "weights.capnp".Tensor;

struct Checkpoint {
  envId @0 :Text;                     # environment the policy was trained on
  algo @1 :Text;                      # run.algo: "td3", "ddpg", "d4pg", "sac" or "dqn"
  hidden @2 :List(UInt32);            # hidden layer sizes of the policy network, an MLP
  updates @3 :UInt64;                 # learner updates done
  envSteps @4 :UInt64;                # environment steps inserted into replay
  policyVersion @5 :UInt64;           # last published policy version
  tensors @6 :List(Tensor);           # networks, target networks, optimiser moments
  adamSteps @7 :List(UInt64);         # Adam step counters, one per optimiser (actor, critics)
  rngState @8 :Text;                  # learner RNG state (polyak::Rng stream format)
  actionBins @9 :UInt32;              # dqn: values per action dimension of its Q head; 0 otherwise
  policyLayers @10 :List(Text);       # the policy network as a chain of layers (common/nn/network.h
                                      # texts); empty: an MLP of `hidden`
}
