// The config zoo: every shipped config loads and validates, and the configuration knows
// exactly the environments the registry builds.
#include <gtest/gtest.h>

#include <algorithm>
#include <filesystem>

#include "actor/envs/registry.h"
#include "common/config.h"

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

TEST(ConfigZooTest, ConfigAcceptsExactlyTheRegisteredEnvironments) {
  auto known = known_env_ids();
  auto registered = env_ids();
  std::sort(known.begin(), known.end());
  std::sort(registered.begin(), registered.end());
  EXPECT_EQ(known, registered);
}

TEST(ConfigZooTest, DefaultConfigIsTheDocumentedDefaultTask) {
  const auto c = load_config(std::string(POLYAK_SOURCE_DIR) + "/deploy/configs/pendulum-td3.toml");
  EXPECT_EQ(c.run.env, "Pendulum-v1");
  EXPECT_EQ(c.run.algo, "td3");
  EXPECT_EQ(c.topology.actors, 2);
  EXPECT_EQ(c.topology.shards, 1);
}

}  // namespace
}  // namespace polyak
