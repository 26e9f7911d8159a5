// Writes what tests/learner/check_onnx.py compares: policies and the actions Polyak's C++
// policy takes for random observations, as CSV (obs_0.., action_0.., printed round-trip exact).
//
//   learner_onnx_export_sample DIR
//     DIR/box.onnx, DIR/box.csv  a NetworkPolicy made directly, on an asymmetric action box
//                                (a wrong offset or half-range shows), exported by export_onnx;
//                                some observations are huge, so that tanh saturates at +-1
//     DIR/run/, DIR/run.csv      a Pendulum-v1 run checkpoint, for `polyak export DIR/run`
//     DIR/sac/, DIR/sac.csv      the same of SAC, whose policy is tanh of its mean, for
//                                `polyak export DIR/sac`
//     DIR/pixels.onnx, .csv      a convolutional policy over a stack of 2 frames of 9 x 7 x 3
//                                pixels 0..255 (pixels, conv2d with padding, batch_norm on the
//                                feature maps and after the flatten, layer_norm on an image, dense),
//                                running statistics away from 0 and 1
//     DIR/sac_layers.onnx, .csv  a SAC policy of layers (dense, layer_norm): tanh of the mean rows
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <vector>

#include "common/rng.h"
#include "learner/checkpoint.h"
#include "learner/sac.h"
#include "learner/td3.h"
#include "learner/onnx_export.h"

namespace {
namespace fs = std::filesystem;
using polyak::NetworkPolicy;

// `rows` observations, uniform in +-spread, the first two scaled by 1e3 (saturation); with
// spread 0, whole pixel values 0..255.
void write_actions(NetworkPolicy& policy, int rows, double spread, uint64_t seed, const fs::path& path) {
  const int od = policy.network().input_size(), ad = policy.action_space().size();
  polyak::Rng rng(seed);
  std::ofstream out(path);
  for (int i = 0; i < od; ++i) out << "obs_" << i << ",";
  for (int i = 0; i < ad; ++i) out << "action_" << i << (i + 1 < ad ? "," : "\n");
  std::vector<float> obs(static_cast<size_t>(od)), action(static_cast<size_t>(ad));
  char cell[32];
  for (int r = 0; r < rows; ++r) {
    for (auto& o : obs) o = spread == 0 ? float(rng.below(256)) : float(rng.uniform(-spread, spread) * (r < 2 ? 1e3 : 1.0));
    policy.act(obs, action);
    for (float o : obs) out << (std::snprintf(cell, sizeof cell, "%.9g", o), cell) << ",";
    for (int i = 0; i < ad; ++i) out << (std::snprintf(cell, sizeof cell, "%.9g", action[size_t(i)]), cell) << (i + 1 < ad ? "," : "\n");
  }
  if (!out) throw std::runtime_error("cannot write " + path.string());
}

// Random running statistics (means around 0, variances 0.5 to 2) for every BatchNorm.
void randomise_state(NetworkPolicy& policy, polyak::Rng& rng) {
  for (const auto& t : policy.network().tensors()) {
    if (!t.state) continue;
    const bool var = t.name.ends_with("running_var");
    for (size_t i = 0; i < t.size(); ++i) {
      policy.network().state()[t.offset + i] = float(var ? rng.uniform(0.5, 2.0) : rng.uniform(-0.5, 0.5));
    }
  }
}

void write_layered_policies(const fs::path& dir, polyak::Rng& rng) {
  polyak::Space image;
  image.dtype = polyak::Dtype::kUint8;
  image.shape = {2, 9, 7, 3};
  image.frames = 2;
  image.low.assign(2 * 9 * 7 * 3, 0);
  image.high.assign(2 * 9 * 7 * 3, 255);
  const polyak::Space box{{-2.0f, 0.5f}, {3.0f, 4.0f}};
  const auto layers = polyak::nn::parse_layers({"pixels", "conv2d(4, kernel 3, stride 2, padding 1)", "batch_norm", "relu",
                                                "conv2d(3, kernel 2, stride 1)", "layer_norm", "tanh", "flatten",
                                                "batch_norm", "dense(8)", "relu", "dense(out)", "tanh"});
  NetworkPolicy pixels(image, {{}, layers}, box, 1);
  pixels.network().init(rng, std::nullopt);
  randomise_state(pixels, rng);
  polyak::learner::export_onnx(pixels, (dir / "pixels.onnx").string());
  write_actions(pixels, 32, 0.0, 15, dir / "pixels.csv");

  const auto sac_layers = polyak::nn::parse_layers({"dense(16)", "layer_norm", "relu", "dense(out)"});
  NetworkPolicy sac(polyak::Space({-1, -1, -1}, {1, 1, 1}), {{}, sac_layers}, box, 1, polyak::PolicyHead::kTanhGaussian);
  sac.network().init(rng, std::nullopt);
  polyak::learner::export_onnx(sac, (dir / "sac_layers.onnx").string());
  write_actions(sac, 64, 4.0, 16, dir / "sac_layers.csv");
}

}  // namespace

int main(int argc, char** argv) {
  if (argc != 2) {
    std::cerr << "usage: learner_onnx_export_sample DIR\n";
    return 2;
  }
  const fs::path dir = argv[1];
  fs::create_directories(dir);
  try {
    NetworkPolicy box(5, {7, 6}, polyak::Space{{-2.0f, 0.5f, -0.1f}, {3.0f, 4.0f, 0.1f}}, 1);
    polyak::Rng rng(11);
    box.network().init(rng, std::nullopt);
    polyak::learner::export_onnx(box, (dir / "box.onnx").string());
    write_actions(box, 64, 3.0, 12, dir / "box.csv");

    polyak::learner::Td3Options o;
    o.obs_dim = 3;  // Pendulum-v1's, so that load_policy rebuilds the policy
    o.action_dim = 1;
    o.hidden = {16, 16};
    o.batch_size = 8;
    polyak::learner::Td3 td3(o);
    td3.actor().init(rng, std::nullopt);  // DDPG's 3e-3 final layer would make every action ~0
    polyak::learner::save_run_checkpoint((dir / "run").string(), td3, {"Pendulum-v1", "td3", 0, 0}, 1);
    const auto policy = polyak::learner::load_policy(polyak::learner::newest_checkpoint((dir / "run").string()));
    write_actions(*policy, 64, 8.0, 13, dir / "run.csv");

    polyak::learner::SacOptions so;
    so.obs_dim = 3;
    so.action_dim = 1;
    so.hidden = {16, 16};
    so.batch_size = 8;
    so.seed = 5;
    polyak::learner::Sac sac(so);  // PyTorch's initialisation: means well away from 0
    polyak::learner::save_run_checkpoint((dir / "sac").string(), sac, {"Pendulum-v1", "sac", 0, 0}, 1);
    const auto sac_policy = polyak::learner::load_policy(polyak::learner::newest_checkpoint((dir / "sac").string()));
    write_actions(*sac_policy, 64, 8.0, 14, dir / "sac.csv");

    write_layered_policies(dir, rng);
  } catch (const std::exception& e) {
    std::cerr << "learner_onnx_export_sample: " << e.what() << "\n";
    return 1;
  }
  return 0;
}
