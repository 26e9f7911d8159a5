// The ONNX export's bytes: every parameter and the action bounds are in the model as the
// C++ policy holds them, the header names IR 7 and opset 13, and an unwritable path is
// refused naming it. That the model computes the policy's actions is checked independently
// by tests/learner/check_onnx.py (ctest learner_onnx_check).
#include "learner/onnx_export.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <filesystem>
#include <string>
#include <unistd.h>
#include <vector>

#include "common/crc32c.h"
#include "common/rng.h"
#include "tests/support/models.h"
#include "tests/support/files.h"

namespace polyak::learner {
namespace {
namespace fs = std::filesystem;
using ::testing::HasSubstr;

template <typename T>
std::string raw(const std::vector<T>& values) {
  return std::string(reinterpret_cast<const char*>(values.data()), values.size() * sizeof(T));
}

NetworkPolicy random_policy() {
  NetworkPolicy p(5, {7, 6}, Space{{-2.0f, 0.5f, -0.1f}, {3.0f, 4.0f, 0.1f}});
  Rng rng(3);
  p.network().init(rng, std::nullopt);
  return p;
}

TEST(OnnxExportTest, HoldsEveryWeightRowMajorOutByInAndEveryBiasAsFloat32) {
  const NetworkPolicy p = random_policy();
  const std::string model = onnx_model(p);
  for (int l = 0; l < testing::mlp(p.network()).num_layers(); ++l) {
    const auto w = testing::mlp(p.network()).weight(l);  // (out x in), column-major
    std::vector<float> row_major;
    for (Eigen::Index r = 0; r < w.rows(); ++r)
      for (Eigen::Index c = 0; c < w.cols(); ++c) row_major.push_back(w(r, c));
    const auto b = testing::mlp(p.network()).bias(l);
    EXPECT_THAT(model, HasSubstr(raw(row_major))) << "layer " << l;
    EXPECT_THAT(model, HasSubstr(raw(std::vector<float>(b.data(), b.data() + b.size())))) << "layer " << l;
  }
}

TEST(OnnxExportTest, HoldsTheActionBoundsAsFloat64LowAndRange) {
  const std::string model = onnx_model(random_policy());
  EXPECT_THAT(model, HasSubstr(raw(std::vector<double>{-2.0, 0.5, double(-0.1f)})));
  // high - low, computed in double from the float bounds as scale_action does
  EXPECT_THAT(model, HasSubstr(raw(std::vector<double>{5.0, 3.5, double(0.1f) - double(-0.1f)})));
}

TEST(OnnxExportTest, DeclaresIrVersion7FirstAndOpset13Last) {
  const std::string model = onnx_model(random_policy());
  EXPECT_EQ(model.substr(0, 2), std::string("\x08\x07", 2));  // field 1 (ir_version), varint 7
  // field 8 (opset_import), 4 bytes: domain "" and version 13
  EXPECT_EQ(model.substr(model.size() - 6), std::string("\x42\x04\x0a\x00\x10\x0d", 6));
}

TEST(OnnxExportTest, BytesAreThoseOfTheEncoderBeforeTheSharedProtobufWriter) {
  // Size and CRC-32C of onnx_model(random_policy()) as the export's own hand encoder made
  // them (commit c167ef4, before common/protobuf_writer): the shared writer must not
  // change a byte.
  const std::string model = onnx_model(random_policy());
  EXPECT_EQ(model.size(), 1875u);
  EXPECT_EQ(crc32c(0, model.data(), model.size()), 0x27617db1u);
}

// SAC's policy is exported as its deterministic action tanh(mean): exactly the model of a
// TD3-style policy holding the mean rows of its last layer, and none of the log-std rows.
TEST(OnnxExportTest, ASacPolicyIsExportedAsTanhOfItsMean) {
  const Space box{{-2.0f, 0.5f, -0.1f}, {3.0f, 4.0f, 0.1f}};
  NetworkPolicy sac(5, {7, 6}, box, 1, PolicyHead::kTanhGaussian);
  Rng rng(3);
  sac.network().init(rng, std::nullopt);
  NetworkPolicy mean(5, {7, 6}, box, 1, PolicyHead::kTanh);
  const nn::Mlp net = deterministic_network(PolicyHead::kTanhGaussian, testing::mlp(sac.network()), 3);
  std::ranges::copy(net.params(), mean.network().params().begin());
  const std::string model = onnx_model(sac);
  EXPECT_EQ(model, onnx_model(mean));
  const auto b = testing::mlp(sac.network()).bias(2);  // 6 values: 3 means, then 3 log-stds
  EXPECT_THAT(model, HasSubstr(raw(std::vector<float>(b.data(), b.data() + 3))));
  EXPECT_THAT(model, ::testing::Not(HasSubstr(raw(std::vector<float>(b.data() + 3, b.data() + 6)))));
}

TEST(OnnxExportTest, ADqnPolicyIsRefusedNamingWhatItIsAndWhatToUseInstead) {
  const Space box{{-2.0f}, {2.0f}};
  const NetworkPolicy dqn(3, {8}, box, 1, PolicyHead::branching_q(11));
  try {
    (void)onnx_model(dqn);
    FAIL() << "exported a dqn policy";
  } catch (const std::invalid_argument& e) {
    EXPECT_THAT(e.what(), HasSubstr("dqn policy (Q values of 11 bins per action dimension"));
    EXPECT_THAT(e.what(), HasSubstr("polyak eval"));
  }
}

TEST(OnnxExportTest, WritesTheModelToTheFile) {
  const NetworkPolicy p = random_policy();
  const fs::path path = fs::temp_directory_path() / ("polyak-onnx-" + std::to_string(getpid()) + ".onnx");
  export_onnx(p, path.string());
  EXPECT_EQ(test::slurp(path), onnx_model(p));
  fs::remove(path);
}

TEST(OnnxExportTest, RefusesAnUnwritablePathNamingIt) {
  try {
    export_onnx(random_policy(), "/nonexistent-polyak-dir/policy.onnx");
    FAIL() << "no exception";
  } catch (const std::runtime_error& e) {
    EXPECT_THAT(e.what(), HasSubstr("/nonexistent-polyak-dir/policy.onnx"));
  }
}

}  // namespace
}  // namespace polyak::learner
