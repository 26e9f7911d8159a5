// The run configuration: TOML -> typed struct, validated when loaded.
//
// Every key is declared once in config.cpp (name, default, allowed values, one-line doc);
// unknown keys, wrong types and values outside the allowed set are refused with the file,
// the key, the value and what is allowed. Combinations that cannot work (a rate limiter
// that would deadlock, a minimum replay size above capacity, ...) are refused with the
// reason.
#pragma once

#include <cstdint>
#include <optional>
#include <stdexcept>
#include <string>
#include <string_view>
#include <vector>

#include "common/config_enums.h"

namespace polyak {

struct ConfigError : std::runtime_error {
  using std::runtime_error::runtime_error;
};

struct RunConfig {
  struct Run {
    std::string name;          // run directory name under runs/; empty: derived
    std::string env = "Pendulum-v1";
    Algo algo = Algo::kTd3;
    uint64_t seed = 0;
    int64_t total_env_steps = 20000;
    std::string runs_dir = "runs";
  } run;
  // Wrappers around run.env's environment (actor/envs/wrappers.h), applied in this order.
  struct Wrappers {
    int action_repeat = 1;    // each action stepped this many times, rewards summed
    bool grayscale = false;   // an RGB image observation to one channel
    std::vector<int> resize;  // empty: none; {height, width}: an image resampled by area
    int frame_stack = 1;      // the last k observations, oldest first
    // The CarRacing document's changes (actor/envs/wrappers.h), CarRacing-v3 only.
    int car_stall_frames = 0;        // 0: none
    double car_stall_speed = 1.0;    // m/s
    double car_stall_penalty = 0;
    double car_grass_penalty = 0;
    bool car_pedal = false;
  } wrappers;
  struct Topology {
    int actors = 2;
    int shards = 1;
    bool share_learner_cpu = false;  // actors and shards may also run on the learner's CPU
  } topology;
  struct Network {
    Transport transport = Transport::kIpc;
    std::string host = "127.0.0.1";
    int base_port = 0;              // tcp: first port; 0 = any free port
  } network;
  struct Actor {
    int envs = 1;                   // environments per actor, acted for by one forward pass
    int send_batch = 16;            // transitions per insert message
    int max_in_flight = 4;          // unacknowledged insert messages per shard
    double resend_after_s = 1.0;    // silence before unacknowledged batches are resent
    bool ack_ledger = false;        // acks-<actor>.csv in the run directory
    int restarts = 3;               // times `polyak train` restarts an actor that died
    int64_t random_steps = 10000;   // uniform-random actions for the first steps (whole run)
    NoiseKind noise = NoiseKind::kGaussian;
    double noise_sigma = 0.1;
    std::vector<double> noise_sigma_per_actor;  // empty: every actor uses noise_sigma
    double noise_sigma_spread = 0;  // Ape-X's alpha: actor i of N uses noise_sigma^(1 + alpha i / (N - 1))
    double noise_theta = 0.15;
    double noise_dt = 1e-2;
    double epsilon = 0.4;           // dqn: epsilon-greedy, the chance of a uniformly random action
    double epsilon_spread = 7;      // dqn: Ape-X's alpha, actor i of N uses epsilon^(1 + alpha i / (N - 1))
  } actor;
  struct Replay {
    int64_t capacity = 200000;      // whole run, split evenly over shards
    int64_t frame_capacity = 0;     // image observations: frames kept, whole run; 0 = derived
    bool compress_frames = true;    // image observations: zstd on the wire (and in the journal)
    int64_t min_size = 10000;       // whole run, split evenly over shards
    double samples_per_insert = 256;
    double error_buffer = 0;        // 0 = derived: smallest deadlock-free value x 4
    RateLimit rate_limit = RateLimit::kBoth;  // who waits to keep the ratio
    SelectorKind selector = SelectorKind::kUniform;
    double priority_exponent = 0.6;    // alpha
    double importance_exponent = 0.4;  // beta at the start (annealed to 1)
    double priority_epsilon = 1e-6;
    int n_step = 1;
    Routing routing = Routing::kRoundRobin;
    Durability durability = Durability::kOs;
    double snapshot_every_s = 60;
    int shard_restarts = 3;
    double max_abs_reward = 0;      // bound on a stored |reward|; 0 = derived from the env's spec
    double max_abs_obs = 0;         // bound on a stored |observation|; 0 = derived from the env's spec
  } replay;
  struct Learner {
    double gamma = 0.98;
    double tau = 0.005;
    int batch_size = 256;
    double actor_lr = 1e-3;
    double critic_lr = 1e-3;
    std::vector<int> hidden = {400, 300};
    // Networks as chains of layers (common/nn/network.h: "conv2d(32, kernel 3, stride 2)",
    // "batch_norm", "dense(out)", ...), one text per layer; empty: MLPs of `hidden` sizes.
    // The actor's chain and the critic's joint chain end in dense(out) (and the actor, for
    // TD3 and DDPG, in tanh); the critic's observation and action branches feed its joint.
    std::vector<std::string> actor_layers;
    // A shared encoder (DrQ-v2, Yarats et al. 2021): the observation goes through these
    // layers once, trained by the critic's loss alone, and the actor and critic layers above
    // take its output (the actor's gradient stops there). Empty: none.
    std::vector<std::string> encoder_layers;
    std::vector<std::string> critic_observation_layers;
    std::vector<std::string> critic_action_layers;
    std::vector<std::string> critic_layers;
    // DrQ's random shift (Kostrikov et al. 2020): every sampled image observation padded by
    // this many pixels (edge replicated) and cropped back at a random offset; 0: none.
    int random_shift = 0;
    InitKind init = InitKind::kPytorch;
    double init_final_scale = 3e-3;  // init "ddpg": the final layer's bound (the paper's 3e-3)
    int policy_delay = 2;
    double target_noise = 0.2;
    double target_noise_clip = 0.5;
    int d4pg_atoms = 51;            // D4PG: atoms of the critic's categorical distribution
    double d4pg_v_min = -150;       // D4PG: its support [v_min, v_max]
    double d4pg_v_max = 150;
    int dqn_bins = 11;              // dqn: values per action dimension, over [-1, 1]
    int dqn_target_period = 0;      // dqn: 0 = Polyak averaging (tau); N = hard copy every N updates
    int publish_every = 10;
    double metrics_every_s = 1.0;
    bool tensorboard = true;        // also write the metrics as TensorBoard events to run_dir/tb
    int prefetch = 2;               // sample requests in flight per shard
    double shard_timeout_s = 3.0;   // a shard silent this long is sampled around until it returns
    int64_t checkpoint_every = 2000;  // updates between checkpoints (0: only at the end)
    int keep_checkpoints = 3;       // newest checkpoints kept in run_dir/checkpoints
    int restarts = 3;               // times `polyak train` restarts a learner that died
    // SAC (learner/sac.h): the temperature alpha and its automatic adjustment.
    double sac_init_temperature = 1.0;         // alpha at the start
    bool sac_learn_temperature = true;         // false: alpha stays sac_init_temperature
    std::optional<double> sac_target_entropy;  // nullopt ("auto"): -action_dim
    double sac_temperature_lr = 3e-4;          // Adam learning rate of log alpha
  } learner;
  // CURVE encryption and client authentication (common/security.h). Paths are relative to
  // the working directory of the processes.
  struct Security {
    bool curve = false;
    std::string server_key;         // .key of the servers (shards, learner)
    std::string server_public_key;  // .pub of the servers, for clients on other hosts
    std::string client_key;         // .key of the clients (actors, learner)
    std::string allowed_clients;    // directory of the .pub files let in
    std::string secret_file;        // without curve: the run secret every connection proves (PLAIN)
  } security;
  struct Eval {
    int64_t every_env_steps = 2000;
    int episodes = 10;
    int confirm_episodes = 0;  // a new best evaluation is run again on this many more
  } eval;

  // Per-shard figures derived from the whole-run ones.
  int64_t shard_capacity() const;
  int64_t shard_frame_capacity() const;  // replay.frame_capacity's share (0: derived per shard)
  int64_t shard_min_size() const;
  int shard_batch(int shard) const;  // share of learner.batch_size drawn from `shard`
  // The exploration noise scale of actor `id` of topology.actors: its entry of
  // actor.noise_sigma_per_actor if given; else, with actor.noise_sigma_spread = alpha > 0,
  // noise_sigma^(1 + alpha id / (actors - 1)) (Ape-X's per-actor rule, see config.cpp);
  // else actor.noise_sigma.
  double noise_sigma(int id) const;
  // The epsilon of actor `id` (dqn): actor.epsilon^(1 + actor.epsilon_spread id / (actors - 1)).
  double epsilon(int id) const;
  // The rate limiter error buffer in use (replay.error_buffer, or the derived default).
  double effective_error_buffer() const;
  // The bound of the final layer's uniform initialisation: learner.init_final_scale with
  // learner.init "ddpg", nullopt (fan-in, as every other layer) with "pytorch".
  std::optional<double> final_layer_bound() const;
};

// Loads a TOML file, applies `overrides` ("section.key=value", value in TOML syntax or a
// bare string), validates. Throws ConfigError naming file, key, value and what is allowed.
// A top-level `base = "other.toml"` (relative to the file's folder) is read first and the
// file's own keys go over it: the zoo's task files build on one base per algorithm
// (deploy/configs/td3-default.toml). Bases may nest (up to 8), not loop.
RunConfig load_config(const std::string& path, const std::vector<std::string>& overrides = {});
// Same from TOML text (`origin` names it in errors).
RunConfig parse_config(const std::string& toml_text, const std::string& origin,
                       const std::vector<std::string>& overrides = {});
// The zoo's file for a task and algorithm (deploy/configs): "pendulum-td3.toml" for
// ("Pendulum-v1", "td3", ""), "pendulum-td3-fast.toml" with variant "fast".
std::string zoo_file_name(const std::string& env_id, const std::string& algo, const std::string& variant = "");
// Applies one "section.key=value" override.
void apply_override(RunConfig& config, const std::string& assignment, const std::string& origin);
// Cross-key checks; throws ConfigError with the reason.
void validate(const RunConfig& config, const std::string& origin);
// The resolved configuration as TOML (every key, with its doc as a comment).
std::string to_toml(const RunConfig& config);
// `text` as an error message quotes it: whole up to `limit` bytes, else its first `limit`
// bytes, "...", and its size ("... (102400 bytes)"), so a huge value cannot flood a terminal.
std::string clip_for_message(std::string_view text, size_t limit = 80);
// Every key as a Markdown table per section: key, default, what is allowed
// (`polyak config --reference`; the README's config reference is this output).
std::string config_reference();

}  // namespace polyak
