#include "common/config.h"

#include "common/nn/network.h"

#include "common/rate_limit_rule.h"

#include <algorithm>
#include <charconv>
#include <cmath>
#include <cstdio>
#include <cctype>
#include <filesystem>
#include <fstream>
#include <functional>
#include <limits>
#include <sstream>
#include <toml++/toml.h>

namespace polyak {

std::string clip_for_message(std::string_view text, size_t limit) {
  if (text.size() <= limit) return std::string(text);
  return std::string(text.substr(0, limit)) + "... (" + std::to_string(text.size()) + " bytes)";
}

namespace {

// One declared key: how to read it from TOML into the struct and how to print it back.
struct Key {
  std::string name;  // "section.key"
  std::string doc;
  std::function<void(RunConfig&, const toml::node&, const std::string& where)> read;
  std::function<std::string(const RunConfig&)> write;
};

[[noreturn]] void fail(const std::string& where, const std::string& key, const std::string& what) {
  throw ConfigError(where + ": key '" + key + "': " + what);
}

std::string show(const toml::node& node) {
  std::ostringstream os;
  if (auto s = node.as_string()) {
    os << '"' << s->get() << '"';
  } else {
    node.visit([&](auto&& n) { os << n; });
  }
  return clip_for_message(os.str());
}

template <class T>
std::string format_value(const T& v) {
  std::ostringstream os;
  if constexpr (std::is_same_v<T, std::string>) {
    // A TOML basic string: quotes, backslashes and control characters must be escaped.
    os << '"';
    for (const char ch : v) {
      const auto u = static_cast<unsigned char>(ch);
      if (ch == '"' || ch == '\\') {
        os << '\\' << ch;
      } else if (u < 0x20 || u == 0x7f) {
        char buf[8];
        std::snprintf(buf, sizeof buf, "\\u%04X", unsigned(u));
        os << buf;
      } else {
        os << ch;
      }
    }
    os << '"';
  } else if constexpr (std::is_same_v<T, bool>) {
    os << (v ? "true" : "false");
  } else if constexpr (std::is_same_v<T, std::vector<int>>) {
    os << '[';
    for (size_t i = 0; i < v.size(); ++i) os << (i ? ", " : "") << v[i];
    os << ']';
  } else if constexpr (std::is_floating_point_v<T>) {
    // The shortest text that reads back as the same double (3e-4 prints as 0.0003, not
    // 0.00029999999999999997): fixed notation unless it is more than 4 characters longer than
    // scientific (1e+12, 1e-08), with ".0" where it would otherwise read as a TOML integer.
    char fixed[400], scientific[32];  // a fixed double can take 300+ digits
    const auto f = std::to_chars(fixed, fixed + sizeof fixed, v, std::chars_format::fixed);
    const auto s = std::to_chars(scientific, scientific + sizeof scientific, v, std::chars_format::scientific);
    const std::string text = f.ec == std::errc() && f.ptr - fixed <= s.ptr - scientific + 4 ? std::string(fixed, f.ptr)
                                                                                           : std::string(scientific, s.ptr);
    os << text;
    if (text.find_first_of(".eEn") == std::string::npos) os << ".0";  // n: inf, nan
  } else {
    os << v;
  }
  return os.str();
}

// Integer key within [lo, hi].
template <class Section, class T>
Key int_key(std::string name, Section RunConfig::*section, T Section::*member, int64_t lo,
            int64_t hi, std::string doc) {
  const std::string allowed =
      "an integer in [" + std::to_string(lo) + ", " + std::to_string(hi) + "]";
  return Key{name, doc + " (" + allowed + ")",
             [=](RunConfig& c, const toml::node& n, const std::string& where) {
               auto v = n.as_integer();
               if (!v) fail(where, name, "got " + show(n) + ", expected " + allowed);
               const int64_t x = v->get();
               if (x < lo || x > hi) fail(where, name, "value " + std::to_string(x) + " out of range; allowed: " + allowed);
               c.*section.*member = static_cast<T>(x);
             },
             [=](const RunConfig& c) { return format_value(c.*section.*member); }};
}

// Floating-point key within [lo, hi] (integers accepted); must be finite.
template <class Section>
Key real_key(std::string name, Section RunConfig::*section, double Section::*member, double lo,
             double hi, std::string doc) {
  std::ostringstream a;
  a << "a finite number in [" << lo << ", " << hi << "]";
  const std::string allowed = a.str();
  return Key{name, doc + " (" + allowed + ")",
             [=](RunConfig& c, const toml::node& n, const std::string& where) {
               std::optional<double> x;
               if (auto f = n.as_floating_point()) x = f->get();
               if (auto i = n.as_integer()) x = static_cast<double>(i->get());
               if (!x) fail(where, name, "got " + show(n) + ", expected " + allowed);
               if (!std::isfinite(*x) || *x < lo || *x > hi) {
                 fail(where, name, "value " + show(n) + " out of range; allowed: " + allowed);
               }
               c.*section.*member = *x;
             },
             [=](const RunConfig& c) { return format_value(c.*section.*member); }};
}

// Free-form string key: any non-empty string, unless `allow_empty`.
template <class Section>
Key string_key(std::string name, Section RunConfig::*section, std::string Section::*member, std::string doc,
               bool allow_empty = false) {
  return Key{name, doc,
             [=](RunConfig& c, const toml::node& n, const std::string& where) {
               auto v = n.as_string();
               if (!v) fail(where, name, "got " + show(n) + ", expected a string");
               if (v->get().empty() && !allow_empty) fail(where, name, "must not be empty");
               c.*section.*member = v->get();
             },
             [=](const RunConfig& c) { return format_value(c.*section.*member); }};
}

// Key naming one value of enum E (common/config_enums.h).
template <class Section, class E>
Key enum_key(std::string name, Section RunConfig::*section, E Section::*member, std::string doc) {
  const std::string allowed = allowed_names<E>();
  return Key{name, doc + " (one of " + allowed + ")",
             [=](RunConfig& c, const toml::node& n, const std::string& where) {
               auto v = n.as_string();
               if (!v) fail(where, name, "got " + show(n) + ", expected a string (one of " + allowed + ")");
               const std::optional<E> value = parse_enum<E>(v->get());
               if (!value) fail(where, name, "value \"" + v->get() + "\" not allowed; allowed: " + allowed);
               c.*section.*member = *value;
             },
             [=](const RunConfig& c) { return format_value(name_of(c.*section.*member)); }};
}

// Boolean key.
template <class Section>
Key bool_key(std::string name, Section RunConfig::*section, bool Section::*member, std::string doc) {
  return Key{name, doc + " (true or false)",
             [=](RunConfig& c, const toml::node& n, const std::string& where) {
               auto v = n.as_boolean();
               if (!v) fail(where, name, "got " + show(n) + ", expected true or false");
               c.*section.*member = v->get();
             },
             [=](const RunConfig& c) { return format_value(c.*section.*member); }};
}

// An array of integers in [lo, hi] of a length `length_ok` accepts.
template <class Section>
Key int_list_key(std::string name, Section RunConfig::*section, std::vector<int> Section::*member, std::string doc,
                 std::string allowed, bool (*length_ok)(std::size_t), int64_t lo, int64_t hi) {
  return Key{name, doc,
             [=](RunConfig& c, const toml::node& n, const std::string& where) {
               auto arr = n.as_array();
               if (!arr || !length_ok(arr->size())) fail(where, name, "got " + show(n) + ", expected " + allowed);
               std::vector<int> values;
               for (const auto& e : *arr) {
                 auto v = e.as_integer();
                 if (!v || v->get() < lo || v->get() > hi) fail(where, name, "element " + show(e) + " not allowed; expected " + allowed);
                 values.push_back(static_cast<int>(v->get()));
               }
               c.*section.*member = values;
             },
             [=](const RunConfig& c) { return format_value(c.*section.*member); }};
}

Key hidden_key() {
  const std::string allowed = "an array of 1 to 8 integers in [1, 4096]";
  return int_list_key("learner.hidden", &RunConfig::learner, &RunConfig::Learner::hidden,
                      "hidden layer sizes of the actor and the critics (" + allowed + ")", allowed,
                      [](std::size_t n) { return n >= 1 && n <= 8; }, 1, 4096);
}

// An array of layer texts (common/nn/network.h), each checked by parse_layer.
Key layers_key(std::string name, std::vector<std::string> RunConfig::Learner::*member, std::string doc) {
  const std::string allowed = "an array of up to 64 layer texts, e.g. [\"conv2d(32, kernel 3, stride 2)\", \"relu\", \"flatten\", \"dense(out)\"]";
  return Key{name, doc + " (" + allowed + ")",
             [=](RunConfig& c, const toml::node& n, const std::string& where) {
               auto arr = n.as_array();
               if (!arr || arr->size() > 64) fail(where, name, "got " + show(n) + ", expected " + allowed);
               std::vector<std::string> values;
               for (const auto& e : *arr) {
                 auto v = e.as_string();
                 if (!v) fail(where, name, "element " + show(e) + " is no string; expected " + allowed);
                 try {
                   values.push_back(nn::describe(nn::parse_layer(v->get())));
                 } catch (const std::invalid_argument& err) {
                   fail(where, name, err.what());
                 }
               }
               c.learner.*member = values;
             },
             [=](const RunConfig& c) {
               std::string out = "[";
               const auto& v = c.learner.*member;
               for (size_t i = 0; i < v.size(); ++i) out += (i ? ", " : "") + format_value(v[i]);
               return out + "]";
             }};
}

Key sigma_per_actor_key() {
  const std::string name = "actor.noise_sigma_per_actor";
  const std::string allowed = "an array of numbers in [0, 10], one per actor (or empty)";
  return Key{name, "noise scale of each actor, overriding actor.noise_sigma (" + allowed + ")",
             [=](RunConfig& c, const toml::node& n, const std::string& where) {
               auto arr = n.as_array();
               if (!arr) fail(where, name, "got " + show(n) + ", expected " + allowed);
               std::vector<double> sigmas;
               for (const auto& e : *arr) {
                 std::optional<double> x;
                 if (auto f = e.as_floating_point()) x = f->get();
                 if (auto i = e.as_integer()) x = double(i->get());
                 if (!x || !std::isfinite(*x) || *x < 0 || *x > 10) fail(where, name, "element " + show(e) + " not allowed; expected " + allowed);
                 sigmas.push_back(*x);
               }
               c.actor.noise_sigma_per_actor = sigmas;
             },
             [](const RunConfig& c) {
               std::ostringstream os;
               os << '[';
               for (size_t i = 0; i < c.actor.noise_sigma_per_actor.size(); ++i) {
                 os << (i ? ", " : "") << format_value(c.actor.noise_sigma_per_actor[i]);
               }
               os << ']';
               return os.str();
             }};
}

Key resize_key() {
  const std::string allowed = "[] (none) or [height, width], each an integer in [1, 4096]";
  return int_list_key("wrappers.resize", &RunConfig::wrappers, &RunConfig::Wrappers::resize,
                      "resample an image observation to this size by area averaging (OpenCV's INTER_AREA, as Gymnasium's "
                      "ResizeObservation): " + allowed,
                      allowed, [](std::size_t n) { return n == 0 || n == 2; }, 1, 4096);
}

// A run directory's name: one path component of plain characters, so it can be neither a
// path of its own ("../x", "a/b") nor break a log line or a terminal (newline, tab, escapes).
Key run_name_key() {
  const std::string name = "run.name";
  const std::string allowed = "letters, digits, '-', '_' and '.', at most 128 of them, not starting with '.'; or empty";
  return Key{name, "run directory name under run.runs_dir; empty: <env>-<algo>-s<seed>-<time> (" + allowed + ")",
             [=](RunConfig& c, const toml::node& n, const std::string& where) {
               auto v = n.as_string();
               if (!v) fail(where, name, "got " + show(n) + ", expected a string of " + allowed);
               const std::string& text = v->get();
               const auto plain = [](char ch) { return std::isalnum(static_cast<unsigned char>(ch)) || ch == '-' || ch == '_' || ch == '.'; };
               const auto bad = std::find_if_not(text.begin(), text.end(), plain);
               if (bad != text.end()) {
                 char code[8];
                 std::snprintf(code, sizeof code, "0x%02X", unsigned(static_cast<unsigned char>(*bad)));
                 fail(where, name, "character " + std::string(code) + " at position " + std::to_string(bad - text.begin()) +
                                       " not allowed; allowed: " + allowed);
               }
               if (text.size() > 128 || (!text.empty() && text[0] == '.')) fail(where, name, "got " + show(n) + "; allowed: " + allowed);
               c.run.name = text;
             },
             [](const RunConfig& c) { return format_value(c.run.name); }};
}

Key seed_key() {
  const std::string name = "run.seed";
  return Key{name, "run seed; every random stream is derived from it (an integer >= 0)",
             [=](RunConfig& c, const toml::node& n, const std::string& where) {
               auto v = n.as_integer();
               if (!v || v->get() < 0) fail(where, name, "got " + show(n) + ", expected an integer >= 0");
               c.run.seed = static_cast<uint64_t>(v->get());
             },
             [](const RunConfig& c) { return format_value(c.run.seed); }};
}

// learner.sac_target_entropy: "auto" (-action_dim, Haarnoja et al. 2018b, section 5) or a
// number.
Key target_entropy_key() {
  const std::string name = "learner.sac_target_entropy";
  const std::string allowed = "\"auto\" or a finite number in [-10000, 10000]";
  return Key{name, "sac: the entropy alpha is adjusted to keep, in nats; \"auto\" is minus the action dimension (" + allowed + ")",
             [=](RunConfig& c, const toml::node& n, const std::string& where) {
               if (auto text = n.as_string()) {
                 if (text->get() != "auto") fail(where, name, "value " + show(n) + " not allowed; allowed: " + allowed);
                 c.learner.sac_target_entropy.reset();
                 return;
               }
               std::optional<double> x;
               if (auto f = n.as_floating_point()) x = f->get();
               if (auto i = n.as_integer()) x = static_cast<double>(i->get());
               if (!x) fail(where, name, "got " + show(n) + ", expected " + allowed);
               if (!std::isfinite(*x) || *x < -1e4 || *x > 1e4) fail(where, name, "value " + show(n) + " out of range; allowed: " + allowed);
               c.learner.sac_target_entropy = *x;
             },
             [](const RunConfig& c) {
               return c.learner.sac_target_entropy ? format_value(*c.learner.sac_target_entropy) : std::string("\"auto\"");
             }};
}

// The keys of [run], [topology], [network], [actor] and [replay], in the order the reference lists them.
std::vector<Key> run_to_replay_keys() {
  using C = RunConfig;
  constexpr int64_t kBig = int64_t{1} << 40;
  return {
      run_name_key(),
      string_key("run.env", &C::run, &C::Run::env, "environment id (Gymnasium's; the registry of actor/envs/spec.cpp: an unknown id is refused naming the known ones)"),
      enum_key("run.algo", &C::run, &C::Run::algo, "update rule"),
      seed_key(),
      int_key("run.total_env_steps", &C::run, &C::Run::total_env_steps, 1, kBig, "environment steps of the whole run (all actors)"),
      string_key("run.runs_dir", &C::run, &C::Run::runs_dir, "folder that holds run directories"),
      int_key("wrappers.action_repeat", &C::wrappers, &C::Wrappers::action_repeat, 1, 1000, "step each action this many times (or until the episode ends), summing the rewards: frame skip; env steps and the time limit count the wrapped steps"),
      bool_key("wrappers.grayscale", &C::wrappers, &C::Wrappers::grayscale, "turn an RGB image observation into one channel (Gymnasium's GrayscaleObservation)"),
      resize_key(),
      int_key("wrappers.car_stall_frames", &C::wrappers, &C::Wrappers::car_stall_frames, 0, 100000, "CarRacing-v3, the CarRacing document's change: end the episode (terminated) once the car's speed has stayed below wrappers.car_stall_speed this many frames in a row, adding wrappers.car_stall_penalty to that frame's reward; 0: never"),
      real_key("wrappers.car_stall_speed", &C::wrappers, &C::Wrappers::car_stall_speed, 1e-6, 1000.0, "CarRacing-v3: the speed (m/s, of the car's hull) below which a frame counts towards wrappers.car_stall_frames"),
      real_key("wrappers.car_stall_penalty", &C::wrappers, &C::Wrappers::car_stall_penalty, -1e6, 1e6, "CarRacing-v3: added to the reward of the frame a stall ends the episode in (the document: a penalty, i.e. negative)"),
      real_key("wrappers.car_grass_penalty", &C::wrappers, &C::Wrappers::car_grass_penalty, 0.0, 1e6, "CarRacing-v3, the CarRacing document's change: subtracted from each frame's reward while no wheel touches the road; 0: none"),
      bool_key("wrappers.car_pedal", &C::wrappers, &C::Wrappers::car_pedal, "CarRacing-v3, the CarRacing document's 2-dim action: (steer, pedal), the pedal > 0 the gas and < 0 the brake: (steer, max(pedal, 0), max(-pedal, 0))"),
      int_key("wrappers.frame_stack", &C::wrappers, &C::Wrappers::frame_stack, 1, 64, "observe the last k observations, oldest first, padded with the first on reset (Gymnasium's FrameStackObservation)"),
      int_key("topology.actors", &C::topology, &C::Topology::actors, 1, 256, "actor processes"),
      int_key("topology.shards", &C::topology, &C::Topology::shards, 1, 64, "replay shard processes"),
      bool_key("topology.share_learner_cpu", &C::topology, &C::Topology::share_learner_cpu, "let actors and shards also run on the learner's CPU (the learner stays pinned to it); for runs whose learner is paced well below its core (replay.rate_limit) while actors need every core"),
      enum_key("network.transport", &C::network, &C::Network::transport, "transport between the processes of a run launched by `polyak train`"),
      string_key("network.host", &C::network, &C::Network::host, "tcp: address the servers bind (127.0.0.1 by default; anything else exposes the run)"),
      int_key("network.base_port", &C::network, &C::Network::base_port, 0, 65000, "tcp: first port (weights, episodes, then one per shard); 0 picks free ports"),
      int_key("actor.envs", &C::actor, &C::Actor::envs, 1, 1024, "environments per actor process, stepped in turn and acted for by one batched forward pass of the policy (each with its own noise, n-step returns and seed)"),
      int_key("actor.send_batch", &C::actor, &C::Actor::send_batch, 1, 4096, "transitions per insert message"),
      int_key("actor.max_in_flight", &C::actor, &C::Actor::max_in_flight, 1, 1024, "unacknowledged insert messages per shard before the actor waits"),
      real_key("actor.resend_after_s", &C::actor, &C::Actor::resend_after_s, 0.01, 3600.0, "seconds a shard may stay silent with batches unacknowledged before the actor resends them"),
      int_key("actor.restarts", &C::actor, &C::Actor::restarts, 0, 1000, "times `polyak train` restarts an actor that died (it continues its replay streams; its unacknowledged transitions are lost)"),
      bool_key("actor.ack_ledger", &C::actor, &C::Actor::ack_ledger, "write acks-<actor>.csv in the run directory: one line per acknowledged insert batch (shard, sequence, count)"),
      int_key("actor.random_steps", &C::actor, &C::Actor::random_steps, 0, kBig, "environment steps (whole run, split over actors) with uniform random actions before the policy acts"),
      enum_key("actor.noise", &C::actor, &C::Actor::noise, "exploration noise added to the policy's action"),
      real_key("actor.noise_sigma", &C::actor, &C::Actor::noise_sigma, 0.0, 10.0, "noise scale, in units of the normalised action range [-1, 1]"),
      sigma_per_actor_key(),
      real_key("actor.noise_sigma_spread", &C::actor, &C::Actor::noise_sigma_spread, 0.0, 100.0, "spreads the noise over the fleet as Ape-X spreads epsilon (Horgan et al. 2018; their alpha is 7): actor i of N uses actor.noise_sigma^(1 + spread i / (N - 1)), so actor 0 keeps noise_sigma and the last the smallest; 0: every actor uses noise_sigma; needs noise_sigma in (0, 1] and no actor.noise_sigma_per_actor"),
      real_key("actor.noise_theta", &C::actor, &C::Actor::noise_theta, 0.0, 100.0, "Ornstein-Uhlenbeck mean reversion rate"),
      real_key("actor.noise_dt", &C::actor, &C::Actor::noise_dt, 1e-6, 10.0, "Ornstein-Uhlenbeck time step"),
      real_key("actor.epsilon", &C::actor, &C::Actor::epsilon, 0.0, 1.0, "dqn: epsilon-greedy exploration, the chance that an action is uniformly random over the bins (Ape-X: 0.4)"),
      real_key("actor.epsilon_spread", &C::actor, &C::Actor::epsilon_spread, 0.0, 100.0, "dqn: actor i of N explores with actor.epsilon^(1 + spread i / (N - 1)) (Horgan et al. 2018, Ape-X: 7), so actor 0 keeps epsilon and the last the smallest; 0: every actor uses epsilon"),
      int_key("replay.capacity", &C::replay, &C::Replay::capacity, 1, kBig, "transitions stored (whole run, split over shards); oldest evicted first"),
      int_key("replay.frame_capacity", &C::replay, &C::Replay::frame_capacity, 0, kBig, "image observations: the frames kept (whole run, split over shards like replay.capacity), each once, shared by the frame stacks and next observations of neighbouring transitions; 0 derives it: capacity x (1 + (wrappers.frame_stack + replay.n_step) / actor.send_batch) plus one insert message of frames; when the frames run out first, the oldest transitions are evicted before replay.capacity is reached"),
      bool_key("replay.compress_frames", &C::replay, &C::Replay::compress_frames, "image observations: the actors send each insert message's frames zstd-compressed (level 1: grey CarRacing frames about 10x smaller for a few per cent of an actor's step), which the journal keeps as they came; false: raw bytes"),
      int_key("replay.min_size", &C::replay, &C::Replay::min_size, 1, kBig, "transitions stored (whole run) before sampling starts"),
      real_key("replay.samples_per_insert", &C::replay, &C::Replay::samples_per_insert, 1e-3, 1e6, "sampled transitions per inserted transition (batch_size x updates per env step)"),
      real_key("replay.error_buffer", &C::replay, &C::Replay::error_buffer, 0.0, 1e12, "allowed deviation from samples_per_insert, in samples; 0 derives a deadlock-free value"),
      enum_key("replay.rate_limit", &C::replay, &C::Replay::rate_limit, "who waits to keep samples_per_insert: both (actors wait when too far ahead, the learner when too far ahead; Reverb's SampleToInsertRatio), learner (only the learner: actors never wait, the learner never samples more than the ratio), off (nobody, once replay.min_size is stored)"),
      enum_key("replay.selector", &C::replay, &C::Replay::selector, "which stored transitions a sample draws: uniformly, or in proportion to priority^alpha (Schaul et al. 2016)"),
      real_key("replay.priority_exponent", &C::replay, &C::Replay::priority_exponent, 0.0, 10.0, "prioritized: alpha, how much priorities matter (0 = uniform; Schaul et al. use 0.6)"),
      real_key("replay.importance_exponent", &C::replay, &C::Replay::importance_exponent, 0.0, 1.0, "prioritized: beta at the start, annealed linearly to 1 at run.total_env_steps (Schaul et al. use 0.4)"),
      real_key("replay.priority_epsilon", &C::replay, &C::Replay::priority_epsilon, 0.0, 1e3, "prioritized: added to |TD error| to make the new priority, so no transition becomes unreachable"),
      int_key("replay.n_step", &C::replay, &C::Replay::n_step, 1, 100, "n of the n-step returns the actors store (1: one-step transitions)"),
      enum_key("replay.routing", &C::replay, &C::Replay::routing, "how actors spread insert batches over the shards"),
      enum_key("replay.durability", &C::replay, &C::Replay::durability, "shard journal: none (memory only), os (journaled before acknowledging: survives a shard's death), fsync (also fdatasync'd per group commit: survives the machine's)"),
      real_key("replay.snapshot_every_s", &C::replay, &C::Replay::snapshot_every_s, 0.1, 86400.0, "seconds between shard snapshots (sooner once the journal outgrows twice the table; recovery replays the journal from the last one)"),
      int_key("replay.shard_restarts", &C::replay, &C::Replay::shard_restarts, 0, 1000, "times `polyak train` restarts a shard that died (not with replay.durability = \"none\": its data died with it)"),
      real_key("replay.max_abs_reward", &C::replay, &C::Replay::max_abs_reward, 0.0, 1e30, "shards refuse an insert with a larger |reward| (an n-step return); 0 derives it: 10 x the environment's largest one-step |reward| (1000 where unknown) x (1 + gamma + ... + gamma^(n_step-1))"),
      real_key("replay.max_abs_obs", &C::replay, &C::Replay::max_abs_obs, 0.0, 1e30, "shards refuse an insert with a larger |observation| component; 0 derives one per component: 10 x the observation space's bound (1e6 where it is unbounded)"),
  };
}

// The keys of [learner], [security] and [eval], in that order.
std::vector<Key> learner_to_eval_keys() {
  using C = RunConfig;
  constexpr int64_t kMax = std::numeric_limits<int32_t>::max();
  constexpr int64_t kBig = int64_t{1} << 40;
  return {
      real_key("learner.gamma", &C::learner, &C::Learner::gamma, 0.0, 1.0, "discount factor"),
      real_key("learner.tau", &C::learner, &C::Learner::tau, 0.0, 1.0, "Polyak averaging rate of the target networks"),
      int_key("learner.batch_size", &C::learner, &C::Learner::batch_size, 1, 65536, "transitions per update (over all shards)"),
      real_key("learner.actor_lr", &C::learner, &C::Learner::actor_lr, 0.0, 1.0, "Adam learning rate of the actor"),
      real_key("learner.critic_lr", &C::learner, &C::Learner::critic_lr, 0.0, 1.0, "Adam learning rate of the critics"),
      hidden_key(),
      layers_key("learner.actor_layers", &C::Learner::actor_layers, "the policy network (the actor; dqn: its Q network) as a chain of layers, ending in dense(out) (TD3 and DDPG: then tanh); empty: an MLP of learner.hidden"),
      layers_key("learner.encoder_layers", &C::Learner::encoder_layers, "a shared encoder (DrQ-v2, Yarats et al. 2021) as a chain of layers: the observation goes through it once per batch, trained by the critic's loss alone (learning rate learner.critic_lr), and learner.actor_layers and the critic's layers take its output, the actor's gradient stopping there; needs learner.actor_layers; empty: none"),
      layers_key("learner.critic_observation_layers", &C::Learner::critic_observation_layers, "the critic's layers for the observation alone, before it joins the action (needs learner.critic_layers; empty: the observation joins as it is)"),
      layers_key("learner.critic_action_layers", &C::Learner::critic_action_layers, "the critic's layers for the action alone, before it joins the observation (needs learner.critic_layers; empty: the action joins as it is)"),
      layers_key("learner.critic_layers", &C::Learner::critic_layers, "the critic's joint chain over the joined observation and action, ending in dense(out); empty: an MLP of learner.hidden over [observation; action]"),
      int_key("learner.random_shift", &C::learner, &C::Learner::random_shift, 0, 16, "DrQ's random shift (Kostrikov et al. 2020): pad every sampled image observation by this many pixels, edges replicated, and crop it back at a random offset (DrQ: 4); 0: none; image observations only"),
      enum_key("learner.init", &C::learner, &C::Learner::init, "initial weights of every network: pytorch (PyTorch's nn.Linear default, as Fujimoto's TD3, Stable-Baselines3 and CleanRL: W and b of every layer uniform in +-1/sqrt(fan_in)), ddpg (Lillicrap et al. 2015, section 7: the same, but the final layer uniform in +-learner.init_final_scale)"),
      real_key("learner.init_final_scale", &C::learner, &C::Learner::init_final_scale, 0.0, 1.0, "init \"ddpg\": bound of the final layer's uniform initial weights and biases (the paper: 3e-3 for low-dimensional inputs)"),
      int_key("learner.policy_delay", &C::learner, &C::Learner::policy_delay, 1, 1000, "critic updates per actor and target update (TD3: 2; ddpg and d4pg use 1; sac: per actor, temperature and target update, 1 in its papers)"),
      real_key("learner.target_noise", &C::learner, &C::Learner::target_noise, 0.0, 10.0, "TD3 target policy smoothing noise std (normalised actions)"),
      real_key("learner.target_noise_clip", &C::learner, &C::Learner::target_noise_clip, 0.0, 10.0, "TD3 clip of the smoothing noise"),
      int_key("learner.d4pg_atoms", &C::learner, &C::Learner::d4pg_atoms, 2, 1001, "D4PG: atoms of the critic's categorical return distribution (Bellemare et al. 2017 and D4PG use 51)"),
      real_key("learner.d4pg_v_min", &C::learner, &C::Learner::d4pg_v_min, -1e6, 1e6, "D4PG: lowest atom of the support, below learner.d4pg_v_max; returns below it count as it"),
      real_key("learner.d4pg_v_max", &C::learner, &C::Learner::d4pg_v_max, -1e6, 1e6, "D4PG: highest atom of the support; returns above it count as it"),
      int_key("learner.dqn_bins", &C::learner, &C::Learner::dqn_bins, 2, 1001, "dqn: each action dimension is split into this many values, -1 + 2j / (bins - 1) for j = 0 .. bins - 1 (a branching Q head: bins outputs per dimension)"),
      int_key("learner.dqn_target_period", &C::learner, &C::Learner::dqn_target_period, 0, kMax, "dqn: 0: the target network follows by Polyak averaging (learner.tau); N > 0: it is copied every N updates (Mnih et al. 2015: 10000)"),
      int_key("learner.publish_every", &C::learner, &C::Learner::publish_every, 1, kMax, "updates between weight publications"),
      real_key("learner.metrics_every_s", &C::learner, &C::Learner::metrics_every_s, 0.01, 3600.0, "seconds between metrics.csv rows"),
      bool_key("learner.tensorboard", &C::learner, &C::Learner::tensorboard, "also write metrics.csv, eval.csv and episodes.csv as TensorBoard event files to the run's tb/ folder (a new file per learner start)"),
      int_key("learner.prefetch", &C::learner, &C::Learner::prefetch, 1, 64, "sample batches in flight"),
      real_key("learner.shard_timeout_s", &C::learner, &C::Learner::shard_timeout_s, 0.0, 3600.0, "seconds a replay shard may stay silent before the learner samples from the others until it answers again (0: wait for every shard)"),
      int_key("learner.checkpoint_every", &C::learner, &C::Learner::checkpoint_every, 0, kBig, "updates between checkpoints (0: only at the end); a restarted learner resumes from the last"),
      int_key("learner.keep_checkpoints", &C::learner, &C::Learner::keep_checkpoints, 1, 1000, "newest checkpoints kept in the run's checkpoints/ folder (checkpoint is a link to the newest)"),
      int_key("learner.restarts", &C::learner, &C::Learner::restarts, 0, 1000, "times `polyak train` restarts a learner that died (it resumes from its last checkpoint)"),
      real_key("learner.sac_init_temperature", &C::learner, &C::Learner::sac_init_temperature, 1e-8, 1e4, "sac: the entropy temperature alpha at the start (Stable-Baselines3: 1)"),
      bool_key("learner.sac_learn_temperature", &C::learner, &C::Learner::sac_learn_temperature, "sac: adjust alpha towards learner.sac_target_entropy (Haarnoja et al. 2018b); false keeps it at sac_init_temperature"),
      target_entropy_key(),
      real_key("learner.sac_temperature_lr", &C::learner, &C::Learner::sac_temperature_lr, 0.0, 1.0, "sac: Adam learning rate of log alpha"),
      bool_key("security.curve", &C::security, &C::Security::curve, "encrypt every connection with CURVE and let in only clients whose key is in security.allowed_clients"),
      string_key("security.server_key", &C::security, &C::Security::server_key, "curve: key file (.key, from `polyak keygen`) of the processes that bind: shards and learner", true),
      string_key("security.server_public_key", &C::security, &C::Security::server_public_key, "curve: the servers' .pub file, for clients that do not hold security.server_key (other hosts)", true),
      string_key("security.client_key", &C::security, &C::Security::client_key, "curve: key file (.key) of the processes that connect: actors and the learner", true),
      string_key("security.allowed_clients", &C::security, &C::Security::allowed_clients, "curve: directory of the .pub files of the clients let in", true),
      string_key("security.secret_file", &C::security, &C::Security::secret_file, "without curve: file (mode 0600) of the run secret every connection must present; `polyak train` writes run_dir/secret", true),
      int_key("eval.every_env_steps", &C::eval, &C::Eval::every_env_steps, 1, kBig, "environment steps between evaluations"),
      int_key("eval.episodes", &C::eval, &C::Eval::episodes, 1, 10000, "episodes per evaluation (deterministic policy)"),
      int_key("eval.confirm_episodes", &C::eval, &C::Eval::confirm_episodes, 0, 10000, "an evaluation that beats the best so far is run again on this many more episodes (from other starts) and kept as the run's best checkpoint only if the mean over all its episodes beats the best's: a best picked on a few episodes is often a lucky draw; 0: the best evaluation's own episodes decide"),
  };
}

// Every key, in the order of the reference page and of to_toml.
const std::vector<Key>& keys() {
  static const std::vector<Key> all = [] {
    std::vector<Key> k = run_to_replay_keys();
    for (auto& key : learner_to_eval_keys()) k.push_back(std::move(key));
    return k;
  }();
  return all;
}

const Key* find_key(const std::string& name) {
  for (const auto& k : keys()) {
    if (k.name == name) return &k;
  }
  return nullptr;
}

std::string known_keys_of(const std::string& section) {
  std::string out;
  for (const auto& k : keys()) {
    if (section.empty() || k.name.rfind(section + ".", 0) == 0) out += (out.empty() ? "" : ", ") + k.name;
  }
  return out;
}

void read_table(RunConfig& config, const toml::table& root, const std::string& where) {
  for (const auto& [section_name, section_node] : root) {
    const std::string section(section_name.str());
    const auto* table = section_node.as_table();
    if (!table) throw ConfigError(where + ": '" + section + "' must be a [section]; sections: run, wrappers, topology, network, actor, replay, learner, security, eval");
    if (known_keys_of(section).empty()) {
      throw ConfigError(where + ": unknown section [" + section + "]; allowed: run, wrappers, topology, network, actor, replay, learner, security, eval");
    }
    for (const auto& [key_name, node] : *table) {
      const std::string name = section + "." + std::string(key_name.str());
      const Key* key = find_key(name);
      if (!key) throw ConfigError(where + ": unknown key '" + name + "'; keys of [" + section + "]: " + known_keys_of(section));
      key->read(config, node, where);
    }
  }
}

}  // namespace

int64_t RunConfig::shard_capacity() const {
  return (replay.capacity + topology.shards - 1) / topology.shards;
}
int64_t RunConfig::shard_frame_capacity() const {
  return (replay.frame_capacity + topology.shards - 1) / topology.shards;
}
int64_t RunConfig::shard_min_size() const {
  return (replay.min_size + topology.shards - 1) / topology.shards;
}
int RunConfig::shard_batch(int shard) const {
  const int base = learner.batch_size / topology.shards;
  return base + (shard < learner.batch_size % topology.shards ? 1 : 0);
}
double RunConfig::noise_sigma(int id) const {
  if (!actor.noise_sigma_per_actor.empty()) return actor.noise_sigma_per_actor.at(size_t(id));
  if (actor.noise_sigma_spread == 0 || topology.actors < 2) return actor.noise_sigma;
  // Ape-X (Horgan et al. 2018, "Distributed Prioritized Experience Replay", §4): actor i of
  // N explores with epsilon^(1 + alpha i / (N - 1)), epsilon 0.4 and alpha 7. Applied to a
  // Gaussian noise scale as RLlib's PerWorkerGaussianNoise applies it.
  const double exponent = 1.0 + actor.noise_sigma_spread * double(id) / double(topology.actors - 1);
  return std::pow(actor.noise_sigma, exponent);
}

double RunConfig::epsilon(int id) const {
  if (actor.epsilon_spread == 0 || topology.actors < 2) return actor.epsilon;
  // Ape-X (Horgan et al. 2018, §4): epsilon_i = epsilon^(1 + alpha i / (N - 1)).
  return std::pow(actor.epsilon, 1.0 + actor.epsilon_spread * double(id) / double(topology.actors - 1));
}

std::optional<double> RunConfig::final_layer_bound() const {
  if (learner.init == InitKind::kDdpg) return learner.init_final_scale;
  return std::nullopt;
}

double RunConfig::effective_error_buffer() const {
  if (replay.error_buffer > 0) return replay.error_buffer;
  // Smallest deadlock-free buffer (common/rate_limit_rule.h), four times over so that
  // neither side waits on every single message.
  return 4.0 * smallest_deadlock_free_error_buffer(replay.samples_per_insert, actor.send_batch, learner.batch_size)
                   .while_sampling;
}

void validate(const RunConfig& c, const std::string& where) {
  const auto& l = c.learner;
  if (l.critic_layers.empty() && (!l.critic_observation_layers.empty() || !l.critic_action_layers.empty())) {
    throw ConfigError(where + ": learner.critic_observation_layers and learner.critic_action_layers need learner.critic_layers, "
                      "the joint chain they feed (ending in dense(out))");
  }
  if (c.run.algo == Algo::kDqn && !(l.critic_layers.empty() && l.critic_observation_layers.empty() && l.critic_action_layers.empty())) {
    throw ConfigError(where + ": run.algo dqn has no critic: its Q network is learner.actor_layers (or learner.hidden)");
  }
  if (!l.encoder_layers.empty() && c.run.algo == Algo::kDqn) {
    throw ConfigError(where + ": learner.encoder_layers: run.algo dqn has no critic to train a shared encoder; put its layers "
                      "in learner.actor_layers");
  }
  if (!l.encoder_layers.empty() && l.actor_layers.empty()) {
    throw ConfigError(where + ": learner.encoder_layers needs learner.actor_layers, the actor's chain on the encoder's output "
                      "(ending in dense(out))");
  }
  if (c.replay.min_size > c.replay.capacity) {
    throw ConfigError(where + ": replay.min_size (" + std::to_string(c.replay.min_size) +
                      ") must not exceed replay.capacity (" + std::to_string(c.replay.capacity) + ")");
  }
  if (c.learner.batch_size < c.topology.shards) {
    throw ConfigError(where + ": learner.batch_size (" + std::to_string(c.learner.batch_size) +
                      ") must be at least topology.shards (" + std::to_string(c.topology.shards) +
                      "): every batch draws from every shard");
  }
  if (c.shard_min_size() < c.shard_batch(0)) {
    throw ConfigError(where + ": replay.min_size per shard (" + std::to_string(c.shard_min_size()) +
                      ") must be at least the batch drawn from one shard (" + std::to_string(c.shard_batch(0)) + ")");
  }
  // The rate limiter's deadlock rule (common/rate_limit_rule.h, the one RateLimiter::check
  // applies): k = actor.send_batch transitions per insert message, m = learner.batch_size
  // per sample request (the sampler splits each batch over the shards by their shares, so
  // one shard can be asked for up to the whole batch). With replay.rate_limit = "learner"
  // or "off" inserts never wait: nothing to check.
  const bool both = c.replay.rate_limit == RateLimit::kBoth;
  const DeadlockFreeErrorBuffer rule =
      smallest_deadlock_free_error_buffer(c.replay.samples_per_insert, c.actor.send_batch, c.learner.batch_size);
  if (both && c.effective_error_buffer() < rule.while_sampling) {
    std::ostringstream os;
    os << where << ": replay.error_buffer (" << c.replay.error_buffer
       << ") would let inserts and samples block each other forever; it must be at least "
       << rule.while_sampling << " = (actor.send_batch * replay.samples_per_insert + learner.batch_size) / 2";
    throw ConfigError(os.str());
  }
  if (both && c.effective_error_buffer() < rule.before_min_size) {
    std::ostringstream os;
    os << where << ": replay.error_buffer (" << c.replay.error_buffer
       << ") would block inserts before replay.min_size is reached, while samples wait for it;"
       << " it must be at least " << rule.before_min_size << " = (actor.send_batch - 1) * replay.samples_per_insert";
    throw ConfigError(os.str());
  }
  if (c.replay.routing == Routing::kByActor && c.topology.actors < c.topology.shards) {
    throw ConfigError(where + ": replay.routing = \"by_actor\" with " + std::to_string(c.topology.actors) + " actors and " +
                      std::to_string(c.topology.shards) + " shards would leave shards empty (and samples waiting on them forever); "
                      "use at least as many actors as shards, or round_robin");
  }
  if (!c.actor.noise_sigma_per_actor.empty() && int(c.actor.noise_sigma_per_actor.size()) != c.topology.actors) {
    throw ConfigError(where + ": actor.noise_sigma_per_actor has " + std::to_string(c.actor.noise_sigma_per_actor.size()) +
                      " entries but topology.actors is " + std::to_string(c.topology.actors) + "; give one per actor or none");
  }
  if (c.actor.noise_sigma_spread > 0 && !c.actor.noise_sigma_per_actor.empty()) {
    throw ConfigError(where + ": actor.noise_sigma_spread and actor.noise_sigma_per_actor both set the actors' noise scales; give one");
  }
  if (c.actor.noise_sigma_spread > 0 && !(c.actor.noise_sigma > 0 && c.actor.noise_sigma <= 1)) {
    throw ConfigError(where + ": actor.noise_sigma_spread needs actor.noise_sigma in (0, 1] (powers of it shrink the scale), got " +
                      format_value(c.actor.noise_sigma));
  }
  if (!(c.learner.d4pg_v_min < c.learner.d4pg_v_max)) {
    throw ConfigError(where + ": learner.d4pg_v_min (" + format_value(c.learner.d4pg_v_min) + ") must be below learner.d4pg_v_max (" +
                      format_value(c.learner.d4pg_v_max) + "): the support [v_min, v_max] of D4PG's critic");
  }
  if (c.actor.random_steps > c.run.total_env_steps) {
    throw ConfigError(where + ": actor.random_steps (" + std::to_string(c.actor.random_steps) +
                      ") exceeds run.total_env_steps (" + std::to_string(c.run.total_env_steps) + ")");
  }
}

void apply_override(RunConfig& config, const std::string& assignment, const std::string& origin) {
  const auto eq = assignment.find('=');
  if (eq == std::string::npos || eq == 0) {
    throw ConfigError(origin + ": override '" + clip_for_message(assignment) + "' is not of the form section.key=value");
  }
  const std::string name = assignment.substr(0, eq);
  const std::string value = assignment.substr(eq + 1);
  const Key* key = find_key(name);
  if (!key) throw ConfigError(origin + ": unknown key '" + clip_for_message(name) + "'; known keys: " + known_keys_of(""));
  toml::table parsed;
  try {
    parsed = toml::parse("v = " + value);
  } catch (const toml::parse_error&) {
    // Not a TOML value: take it as a bare string (e.g. --set run.env=Pendulum-v1).
    parsed = toml::table{{"v", value}};
  }
  key->read(config, *parsed.get("v"), origin + " (--set " + name + "=" + clip_for_message(value) + ")");
}

namespace {

std::string read_file(const std::string& path, const std::string& wanted_by) {
  std::ifstream in(path);
  if (!in) throw ConfigError((wanted_by.empty() ? "" : wanted_by + ": ") + path + ": cannot open config file");
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

constexpr int kMaxBaseDepth = 8;

// Reads `text` (from `origin`) into `config`: first the file named by its top-level `base`
// key, if any (a path relative to origin's folder), then its own sections over it.
// `chain` holds the files being read, to refuse a loop.
void read_layer(RunConfig& config, const std::string& text, const std::string& origin,
                std::vector<std::string>& chain) {
  toml::table root;
  try {
    root = toml::parse(text, origin);
  } catch (const toml::parse_error& e) {
    std::ostringstream os;
    os << origin << ":" << e.source().begin.line << ":" << e.source().begin.column
       << ": invalid TOML: " << e.description();
    throw ConfigError(os.str());
  }
  if (const toml::node* base = root.get("base")) {
    const auto name = base->as_string();
    if (!name || name->get().empty()) {
      throw ConfigError(origin + ": key 'base': got " + show(*base) + ", expected the path of a config file (a string)");
    }
    const std::string path = (std::filesystem::path(origin).parent_path() / name->get()).lexically_normal().string();
    if (std::find(chain.begin(), chain.end(), path) != chain.end()) {
      throw ConfigError(origin + ": key 'base': \"" + name->get() + "\" leads back to " + path + ", which is already being read");
    }
    if (int(chain.size()) >= kMaxBaseDepth) {
      throw ConfigError(origin + ": key 'base': more than " + std::to_string(kMaxBaseDepth) + " nested bases");
    }
    chain.push_back(path);
    read_layer(config, read_file(path, origin + " (base)"), path, chain);
    chain.pop_back();
    root.erase("base");
  }
  read_table(config, root, origin);
}

}  // namespace

RunConfig parse_config(const std::string& text, const std::string& origin,
                       const std::vector<std::string>& overrides) {
  RunConfig config;
  std::vector<std::string> chain = {std::filesystem::path(origin).lexically_normal().string()};
  read_layer(config, text, origin, chain);
  for (const auto& o : overrides) apply_override(config, o, "command line");
  validate(config, origin);
  return config;
}

RunConfig load_config(const std::string& path, const std::vector<std::string>& overrides) {
  return parse_config(read_file(path, ""), path, overrides);
}

std::string zoo_file_name(const std::string& env_id, const std::string& algo, const std::string& variant) {
  // Pendulum-v1 -> pendulum, LunarLanderContinuous-v3 -> lunarlander: lower case, without
  // the version and without "continuous".
  std::string task = env_id.substr(0, env_id.rfind("-v"));
  std::transform(task.begin(), task.end(), task.begin(), [](unsigned char ch) { return char(std::tolower(ch)); });
  if (const auto at = task.find("continuous"); at != std::string::npos) task.erase(at, 10);
  return task + "-" + algo + (variant.empty() ? "" : "-" + variant) + ".toml";
}

namespace {

// Every key in the schema's order, with on_section(name) called before the first key of each
// section ("learner" for learner.batch_size) and on_key(key, its name within the section).
template <typename OnSection, typename OnKey>
void each_key_by_section(OnSection on_section, OnKey on_key) {
  std::string section;
  for (const auto& k : keys()) {
    const auto dot = k.name.find('.');
    if (const std::string s = k.name.substr(0, dot); s != section) {
      on_section(s, section.empty());
      section = s;
    }
    on_key(k, k.name.substr(dot + 1));
  }
}

}  // namespace

std::string to_toml(const RunConfig& config) {
  std::ostringstream os;
  each_key_by_section([&](const std::string& s, bool first) { os << (first ? "" : "\n") << "[" << s << "]\n"; },
                      [&](const Key& k, const std::string& name) {
                        os << "# " << k.doc << "\n" << name << " = " << k.write(config) << "\n";
                      });
  return os.str();
}

std::string config_reference() {
  const RunConfig defaults;
  std::ostringstream os;
  each_key_by_section(
      [&](const std::string& s, bool first) {
        os << (first ? "" : "\n") << "### [" << s << "]\n\n| key | default | meaning |\n|---|---|---|\n";
      },
      [&](const Key& k, const std::string&) {
        std::string doc = k.doc;
        // Markdown table cells: a '|' ends the cell, a '<' starts HTML.
        for (std::string::size_type at = 0; (at = doc.find('|', at)) != std::string::npos; at += 2) doc.replace(at, 1, "\\|");
        for (std::string::size_type at = 0; (at = doc.find('<', at)) != std::string::npos; at += 4) doc.replace(at, 1, "&lt;");
        os << "| `" << k.name << "` | `" << k.write(defaults) << "` | " << doc << " |\n";
      });
  return os.str();
}

}  // namespace polyak
