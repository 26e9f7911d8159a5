# Policy weights, published by the learner to the actors (latest version wins), and the
# tensors that checkpoints are made of.
@0xffeb5cd7018e4f05;

using Cxx = import "/capnp/c++.capnp";
$Cxx.namespace("polyak::proto");

# A dense float32 tensor. Values are in column-major order (first index fastest), as Eigen
# stores matrices: for a weight matrix W (out x in), shape = [out, in].
struct Tensor {
  name @0 :Text;                      # e.g. "actor.0.weight", "actor.0.bias"
  shape @1 :List(UInt32);             # dimensions; product = values length
  values @2 :List(Float32);           # the entries, column-major for matrices
}

struct PolicyWeights {
  version @0 :UInt64;                 # policy version, +1 per publish; 0 = initial weights
  updates @1 :UInt64;                 # learner updates done when these weights were taken
  envSteps @2 :UInt64;                # environment steps known to the learner at that moment
  layers @3 :List(Tensor);            # actor network: per layer weight then bias (and a norm's statistics)
}
