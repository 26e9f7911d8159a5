// The config zoo: every shipped config loads and validates, and the configuration knows
// exactly the environments the registry builds.
#include <gtest/gtest.h>

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <regex>
#include <string>
#include <vector>

#include "actor/envs/registry.h"
#include "common/config.h"
#include "tests/support/fake_run.h"
#include "tests/support/files.h"

namespace polyak {
namespace {

TEST(ConfigZooTest, EveryShippedConfigLoadsAndNamesARegisteredEnvironment) {
  int configs = 0;
  for (const auto& entry : std::filesystem::directory_iterator(std::string(POLYAK_SOURCE_DIR) + "/deploy/configs")) {
    if (entry.path().extension() != ".toml") continue;
    SCOPED_TRACE(entry.path().string());
    RunConfig c;
    ASSERT_NO_THROW(c = load_config(entry.path().string()));
    EXPECT_NO_THROW(make_env(c.run.env));
    ++configs;
  }
  EXPECT_GE(configs, 3);
}

TEST(ConfigZooTest, EveryTaskFileIsNamedForItsEnvironmentAndAlgorithmAndBuildsOnItsBase) {
  // `polyak train ENV_ID --algo A [--variant V]` finds <task>-<algo>[-<variant>].toml: each
  // such file must be what that name promises.
  int entries = 0;
  for (const auto& entry : std::filesystem::directory_iterator(std::string(POLYAK_SOURCE_DIR) + "/deploy/configs")) {
    const std::string file = entry.path().filename().string();
    if (entry.path().extension() != ".toml" || file.find("-default.toml") != std::string::npos) continue;
    SCOPED_TRACE(file);
    const RunConfig c = load_config(entry.path().string());
    const std::string plain = zoo_file_name(c.run.env, name_of(c.run.algo));
    const std::string stem = plain.substr(0, plain.size() - 5);
    EXPECT_TRUE(file == plain || file.rfind(stem + "-", 0) == 0) << "expected " << plain << " or " << stem << "-<variant>.toml";
    std::ifstream in(entry.path());
    const std::string text((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    // Its base is the algorithm's defaults or another entry of the same algorithm.
    std::smatch base;
    ASSERT_TRUE(std::regex_search(text, base, std::regex("base = \"([^\"]+)\""))) << "no base";
    if (base[1] != name_of(c.run.algo) + "-default.toml") {
      EXPECT_EQ(load_config(std::string(POLYAK_SOURCE_DIR) + "/deploy/configs/" + std::string(base[1])).run.algo, c.run.algo)
          << "base " << base[1];
    }
    ++entries;
  }
  EXPECT_GE(entries, 8);
  for (const std::string& id : env_ids()) {
    if (id.find("Hardcore") != std::string::npos) continue;  // no literature config
    if (env_spec(id).observation.dtype != Dtype::kFloat32) continue;  // pixels: no vector learner trains them
    EXPECT_TRUE(std::filesystem::exists(std::string(POLYAK_SOURCE_DIR) + "/deploy/configs/" + zoo_file_name(id, "td3")))
        << id << " has no td3 zoo entry";
  }
}

TEST(ConfigZooTest, DefaultConfigIsTheDocumentedDefaultTask) {
  const auto c = load_config(std::string(POLYAK_SOURCE_DIR) + "/deploy/configs/pendulum-td3.toml");
  EXPECT_EQ(c.run.env, "Pendulum-v1");
  EXPECT_EQ(c.run.algo, Algo::kTd3);
  EXPECT_EQ(c.topology.actors, 2);
  EXPECT_EQ(c.topology.shards, 1);
}

TEST(ConfigZooTest, OnlyTheDdpgPapersBaseStartsAsThePaperZooEntriesStartAsPyTorch) {
  const std::string dir = std::string(POLYAK_SOURCE_DIR) + "/deploy/configs/";
  EXPECT_EQ(load_config(dir + "ddpg-default.toml").final_layer_bound(), std::optional<double>(3e-3));
  int zoo_entries = 0;
  for (const auto& entry : std::filesystem::directory_iterator(dir)) {
    std::ifstream in(entry.path());
    const std::string text{std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
    if (text.find("rl-baselines3-zoo") == std::string::npos) continue;  // not from the zoo
    SCOPED_TRACE(entry.path().filename().string());
    EXPECT_FALSE(load_config(entry.path().string()).final_layer_bound().has_value());
    ++zoo_entries;
  }
  EXPECT_GE(zoo_entries, 8);
}

}  // namespace
}  // namespace polyak

namespace polyak {
namespace {

TEST(ZooVariantTest, AVariantWithoutAnAlgorithmTakesTheOneEntryThatHasIt) {
  // BipedalWalker's fast entry is SAC's: --variant fast alone finds it.
  const auto out = test::run_polyak("config BipedalWalker-v3 --variant fast");
  ASSERT_EQ(out.status, 0) << out.text;
  EXPECT_NE(out.text.find("algo = \"sac\""), std::string::npos) << out.text;
  // Without a variant the default algorithm stays TD3.
  const auto plain = test::run_polyak("config BipedalWalker-v3");
  ASSERT_EQ(plain.status, 0) << plain.text;
  EXPECT_NE(plain.text.find("algo = \"td3\""), std::string::npos) << plain.text;
}

// `polyak train ENV_ID --variant fast` picks the task's best entry: so a task has at most
// one fast entry, and --variant fast alone finds it.
TEST(ZooVariantTest, EveryTaskWithAFastEntryHasExactlyOneAndVariantFastFindsIt) {
  int tasks = 0;
  for (const std::string& id : env_ids()) {
    std::vector<std::string> fast;
    for (Algo algo : {Algo::kTd3, Algo::kDdpg, Algo::kD4pg, Algo::kSac, Algo::kDqn}) {
      const std::string file = zoo_file_name(id, name_of(algo), "fast");
      if (std::filesystem::exists(std::string(POLYAK_SOURCE_DIR) + "/deploy/configs/" + file)) fast.push_back(file);
    }
    if (fast.empty()) continue;
    SCOPED_TRACE(id);
    EXPECT_EQ(fast.size(), 1u) << fast[0] << " and " << fast.back();
    const auto out = test::run_polyak("config " + id + " --variant fast");
    EXPECT_EQ(out.status, 0) << out.text;
    ++tasks;
  }
  EXPECT_GE(tasks, 3);  // Pendulum, LunarLander, BipedalWalker
}

TEST(ZooVariantTest, AVariantSeveralAlgorithmsHaveNeedsAnAlgorithm) {
  const test::ScratchDir zoo("zoo-variant");
  const std::filesystem::path configs = std::filesystem::path(POLYAK_SOURCE_DIR) / "deploy" / "configs";
  for (const char* file : {"td3-default.toml", "sac-default.toml", "pendulum-td3-fast.toml"}) {
    std::filesystem::copy_file(configs / file, zoo.path() / file);
  }
  std::ofstream(zoo.path() / "pendulum-sac-fast.toml") << "base = \"sac-default.toml\"\n[run]\nenv = \"Pendulum-v1\"\n";
  const auto out = test::run_polyak("config Pendulum-v1 --variant fast", "POLYAK_CONFIGS=" + zoo.path().string());
  EXPECT_EQ(out.status, 2) << out.text;
  EXPECT_NE(out.text.find("for several algorithms (pendulum-td3-fast.toml, pendulum-sac-fast.toml): choose one with --algo"),
            std::string::npos)
      << out.text;
  const auto chosen = test::run_polyak("config Pendulum-v1 --variant fast --algo sac", "POLYAK_CONFIGS=" + zoo.path().string());
  EXPECT_EQ(chosen.status, 0) << chosen.text;
}

}  // namespace
}  // namespace polyak
