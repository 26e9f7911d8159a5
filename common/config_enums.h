// The config keys that take one of a few named values, as enums. They are parsed once, when
// the config is read (common/config.cpp), and compared as enums everywhere after; the names
// below are the only spelling of each value: what the config allows, what to_toml writes,
// what run names, checkpoints, logs and a shard's SETTINGS file say.
//
// A new value is one enumerator and one name (in the same position); a new key of this
// kind is one enum and one EnumNames specialisation.
#pragma once

#include <array>
#include <cstddef>
#include <optional>
#include <string>
#include <string_view>

namespace polyak {

enum class Algo { kTd3, kDdpg, kD4pg, kSac, kDqn };  // run.algo
enum class Transport { kIpc, kTcp };               // network.transport
enum class NoiseKind { kGaussian, kOu, kNone };    // actor.noise
// replay.rate_limit: who waits to keep samples_per_insert (replay/rate_limiter.h).
enum class RateLimit { kBoth, kLearner, kOff };
enum class SelectorKind { kUniform, kPrioritized };  // replay.selector
enum class Routing {                               // replay.routing
  kRoundRobin,  // over the shards with room in their window
  kByActor,     // every batch to shard actor_id % shards
};
enum class Durability { kNone, kOs, kFsync };      // replay.durability
// learner.init: how every network's weights start (common/nn/mlp.h).
enum class InitKind {
  kPytorch,  // PyTorch's nn.Linear default: every layer fan-in uniform
  kDdpg,     // Lillicrap et al. 2015: fan-in uniform, the final layer U(+-learner.init_final_scale)
};

template <class E>
struct EnumNames;
template <>
struct EnumNames<Algo> {
  static constexpr std::array<std::string_view, 5> names = {"td3", "ddpg", "d4pg", "sac", "dqn"};
};
template <>
struct EnumNames<Transport> {
  static constexpr std::array<std::string_view, 2> names = {"ipc", "tcp"};
};
template <>
struct EnumNames<NoiseKind> {
  static constexpr std::array<std::string_view, 3> names = {"gaussian", "ou", "none"};
};
template <>
struct EnumNames<RateLimit> {
  static constexpr std::array<std::string_view, 3> names = {"both", "learner", "off"};
};
template <>
struct EnumNames<SelectorKind> {
  static constexpr std::array<std::string_view, 2> names = {"uniform", "prioritized"};
};
template <>
struct EnumNames<Routing> {
  static constexpr std::array<std::string_view, 2> names = {"round_robin", "by_actor"};
};
template <>
struct EnumNames<Durability> {
  static constexpr std::array<std::string_view, 3> names = {"none", "os", "fsync"};
};

template <>
struct EnumNames<InitKind> {
  static constexpr std::array<std::string_view, 2> names = {"pytorch", "ddpg"};
};

template <class E>
std::string name_of(E value) {
  return std::string(EnumNames<E>::names.at(static_cast<size_t>(value)));
}

// The value named `name`, or nullopt.
template <class E>
std::optional<E> parse_enum(std::string_view name) {
  const auto& names = EnumNames<E>::names;
  for (size_t i = 0; i < names.size(); ++i) {
    if (names[i] == name) return static_cast<E>(i);
  }
  return std::nullopt;
}

// "\"td3\", \"ddpg\"": the allowed names, for error messages and the config reference.
template <class E>
std::string allowed_names() {
  std::string out;
  for (const auto name : EnumNames<E>::names) out += (out.empty() ? "\"" : ", \"") + std::string(name) + "\"";
  return out;
}

}  // namespace polyak
