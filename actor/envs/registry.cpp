#include "actor/envs/registry.h"

#include <stdexcept>

#include "actor/envs/bipedal_walker.h"
#include "actor/envs/car_racing.h"
#include "actor/envs/lunar_lander.h"
#include "actor/envs/mountain_car_continuous.h"
#include "actor/envs/pendulum.h"

namespace polyak {
namespace {

struct EnvFactory {
  std::string_view id;
  std::unique_ptr<Env> (*make)();
};

template <typename E>
std::unique_ptr<Env> make() {
  return std::make_unique<E>();
}

template <bool kHardcore>
std::unique_ptr<Env> make_bipedal_walker() {
  return std::make_unique<BipedalWalker>(kHardcore);
}

template <bool kContinuous>
std::unique_ptr<Env> make_car_racing() {
  CarRacingOptions options;
  options.continuous = kContinuous;
  return std::make_unique<CarRacing>(options);
}

// One line per spec of actor/envs/spec.cpp (tests/actor/envs/registry_test checks both ways).
constexpr EnvFactory kFactories[] = {
    {"Pendulum-v1", &make<Pendulum>},
    {"MountainCarContinuous-v0", &make<MountainCarContinuous>},
    {"LunarLanderContinuous-v3", &make<LunarLanderContinuous>},
    {"BipedalWalker-v3", &make_bipedal_walker<false>},
    {"BipedalWalkerHardcore-v3", &make_bipedal_walker<true>},
    {"CarRacing-v3", &make_car_racing<true>},
    {"CarRacingDiscrete-v3", &make_car_racing<false>},
};

}  // namespace

std::unique_ptr<Env> make_env(std::string_view id) {
  const EnvSpec& spec = env_spec(id);  // throws for an unknown id, naming the known ones
  for (const EnvFactory& factory : kFactories) {
    if (factory.id == spec.id) return factory.make();
  }
  throw std::logic_error("environment '" + spec.id + "' has a spec but no factory in actor/envs/registry.cpp");
}

}  // namespace polyak
