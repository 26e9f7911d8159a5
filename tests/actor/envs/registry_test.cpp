#include "actor/envs/registry.h"

#include <gtest/gtest.h>

#include <stdexcept>
#include <string>
#include <vector>

namespace polyak {
namespace {

TEST(RegistryTest, MakesEveryListedEnvironmentUnderItsId) {
  const std::vector<std::string> ids = env_ids();
  EXPECT_EQ(ids, (std::vector<std::string>{"Pendulum-v1", "MountainCarContinuous-v0", "LunarLanderContinuous-v3",
                                            "BipedalWalker-v3", "BipedalWalkerHardcore-v3", "CarRacing-v3",
                                            "CarRacingDiscrete-v3"}));
  for (const std::string& id : ids) {
    const auto env = make_env(id);
    ASSERT_NE(env, nullptr);
    EXPECT_EQ(env->id(), id);
    EXPECT_EQ(&env->spec(), &env_spec(id));  // the registry's spec, not a copy
  }
}

TEST(RegistryTest, RefusesAnUnknownIdNamingTheKnownOnes) {
  try {
    make_env("CartPole-v1");
    FAIL() << "expected std::invalid_argument";
  } catch (const std::invalid_argument& e) {
    EXPECT_STREQ(e.what(),
                 "unknown environment 'CartPole-v1'; known: Pendulum-v1, MountainCarContinuous-v0, "
                 "LunarLanderContinuous-v3, BipedalWalker-v3, BipedalWalkerHardcore-v3, CarRacing-v3, "
                 "CarRacingDiscrete-v3");
  }
}

}  // namespace
}  // namespace polyak
