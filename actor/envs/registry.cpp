#include "actor/envs/registry.h"

#include <stdexcept>

#include "actor/envs/bipedal_walker.h"
#include "actor/envs/lunar_lander.h"
#include "actor/envs/mountain_car_continuous.h"
#include "actor/envs/pendulum.h"

namespace polyak {
namespace {

struct EnvEntry {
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

constexpr EnvEntry kEnvs[] = {
    {"Pendulum-v1", &make<Pendulum>},
    {"MountainCarContinuous-v0", &make<MountainCarContinuous>},
    {"LunarLanderContinuous-v3", &make<LunarLanderContinuous>},
    {"BipedalWalker-v3", &make_bipedal_walker<false>},
    {"BipedalWalkerHardcore-v3", &make_bipedal_walker<true>},
};

}  // namespace

std::unique_ptr<Env> make_env(std::string_view id) {
  for (const EnvEntry& entry : kEnvs) {
    if (entry.id == id) return entry.make();
  }
  std::string known;
  for (const EnvEntry& entry : kEnvs) {
    if (!known.empty()) known += ", ";
    known += entry.id;
  }
  throw std::invalid_argument("unknown environment '" + std::string(id) + "'; known: " + known);
}

std::vector<std::string> env_ids() {
  std::vector<std::string> ids;
  for (const EnvEntry& entry : kEnvs) ids.emplace_back(entry.id);
  return ids;
}

}  // namespace polyak
