// The run configuration: TOML text -> validated RunConfig, overrides, and back to TOML.
#include "common/config.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <unistd.h>

namespace polyak {
namespace {

using ::testing::AllOf;
using ::testing::HasSubstr;
using ::testing::Not;
using ::testing::StartsWith;

// The message of the ConfigError that parsing `text` throws ("" if it parses).
std::string error_of(const std::string& text, const std::vector<std::string>& overrides = {},
                     const std::string& origin = "test.toml") {
  try {
    parse_config(text, origin, overrides);
  } catch (const ConfigError& e) {
    return e.what();
  }
  return "";
}

// Writes `files` (name -> text) into a fresh folder; returns its path.
std::filesystem::path write_files(const std::string& folder, const std::vector<std::pair<std::string, std::string>>& files) {
  const auto dir = std::filesystem::temp_directory_path() / (folder + "-" + std::to_string(::getpid()));
  std::filesystem::remove_all(dir);
  std::filesystem::create_directories(dir);
  for (const auto& [name, text] : files) std::ofstream(dir / name) << text;
  return dir;
}

TEST(ConfigTest, ABaseIsReadFirstAndTheFileGoesOverIt) {
  const auto dir = write_files("polyak-config-base", {
      {"algo.toml", "[learner]\ngamma = 0.9\ntau = 0.01\n[run]\nalgo = \"ddpg\"\n"},
      {"mid.toml", "base = \"algo.toml\"\n[learner]\ntau = 0.02\nbatch_size = 32\n"},
      {"task.toml", "base = \"mid.toml\"\n[learner]\nbatch_size = 64\n"}});
  const RunConfig c = load_config((dir / "task.toml").string(), {"learner.gamma=0.95"});
  EXPECT_EQ(c.run.algo, Algo::kDdpg);        // from the base of the base
  EXPECT_EQ(c.learner.tau, 0.02);       // mid over algo
  EXPECT_EQ(c.learner.batch_size, 64);  // task over mid
  EXPECT_EQ(c.learner.gamma, 0.95);     // the command line over all
  std::filesystem::remove_all(dir);
}

TEST(ConfigTest, BaseErrorsNameTheFileTheyAreIn) {
  const auto dir = write_files("polyak-config-base-errors", {
      {"bad-key.toml", "[learner]\ngama = 0.9\n"},
      {"uses-bad.toml", "base = \"bad-key.toml\"\n"},
      {"loop-a.toml", "base = \"loop-b.toml\"\n"},
      {"loop-b.toml", "base = \"loop-a.toml\"\n"},
      {"missing.toml", "base = \"nowhere.toml\"\n"},
      {"not-a-string.toml", "base = 3\n"}});
  const auto error = [&](const std::string& file) {
    try {
      load_config((dir / file).string());
    } catch (const ConfigError& e) {
      return std::string(e.what());
    }
    return std::string();
  };
  EXPECT_THAT(error("uses-bad.toml"), AllOf(HasSubstr("bad-key.toml"), HasSubstr("learner.gama")));
  EXPECT_THAT(error("loop-a.toml"), HasSubstr("already being read"));
  EXPECT_THAT(error("missing.toml"), AllOf(HasSubstr("missing.toml"), HasSubstr("nowhere.toml"), HasSubstr("cannot open")));
  EXPECT_THAT(error("not-a-string.toml"), AllOf(HasSubstr("'base'"), HasSubstr("expected the path")));
  std::filesystem::remove_all(dir);
}

TEST(ConfigTest, ZooFileNamesDropVersionAndContinuous) {
  EXPECT_EQ(zoo_file_name("Pendulum-v1", "td3"), "pendulum-td3.toml");
  EXPECT_EQ(zoo_file_name("LunarLanderContinuous-v3", "td3", "fast"), "lunarlander-td3-fast.toml");
  EXPECT_EQ(zoo_file_name("MountainCarContinuous-v0", "ddpg"), "mountaincar-ddpg.toml");
  EXPECT_EQ(zoo_file_name("BipedalWalkerHardcore-v3", "td3"), "bipedalwalkerhardcore-td3.toml");
}

TEST(ConfigTest, TheReferenceListsEveryKeyWithItsDefault) {
  const std::string reference = config_reference();
  const std::string resolved = to_toml(RunConfig{});
  for (const std::string key : {"run.env", "learner.hidden", "replay.rate_limit", "eval.episodes"}) {
    EXPECT_THAT(reference, HasSubstr("| `" + key + "` |"));
  }
  EXPECT_THAT(reference, HasSubstr("| `learner.hidden` | `[400, 300]` |"));
  // One row per key: as many as to_toml writes assignments.
  const auto count = [](const std::string& text, const auto& is_row) {
    std::istringstream in(text);
    int n = 0;
    for (std::string line; std::getline(in, line);) n += is_row(line) ? 1 : 0;
    return n;
  };
  const int rows = count(reference, [](const std::string& l) { return l.rfind("| `", 0) == 0; });
  const int keys = count(resolved, [](const std::string& l) { return !l.empty() && l[0] != '#' && l[0] != '['; });
  EXPECT_EQ(rows, keys);
  EXPECT_GT(keys, 50);
}

TEST(ConfigTest, EmptyTextGivesTheDefaults) {
  const RunConfig c = parse_config("", "empty.toml");
  const RunConfig defaults;
  EXPECT_EQ(c.run.env, "Pendulum-v1");
  EXPECT_EQ(c.run.algo, Algo::kTd3);
  EXPECT_EQ(c.run.seed, 0u);
  EXPECT_EQ(c.topology.actors, 2);
  EXPECT_EQ(c.topology.shards, 1);
  EXPECT_EQ(c.replay.capacity, 200000);
  EXPECT_EQ(c.replay.min_size, 10000);
  EXPECT_DOUBLE_EQ(c.replay.samples_per_insert, 256);
  EXPECT_DOUBLE_EQ(c.replay.error_buffer, 0);
  EXPECT_DOUBLE_EQ(c.learner.gamma, 0.98);
  EXPECT_EQ(c.learner.hidden, (std::vector<int>{400, 300}));
  EXPECT_EQ(to_toml(c), to_toml(defaults));  // and every other key too
}

TEST(ConfigTest, ReadsTheKeysGiven) {
  const RunConfig c = parse_config(R"(
[run]
env = "MountainCarContinuous-v0"
algo = "ddpg"
seed = 7
[learner]
gamma = 0.99
hidden = [64, 32, 16]
actor_lr = 3e-4
critic_lr = 1      # integers are accepted for real keys
[replay]
capacity = 50000
min_size = 1000
)", "given.toml");
  EXPECT_EQ(c.run.env, "MountainCarContinuous-v0");
  EXPECT_EQ(c.run.algo, Algo::kDdpg);
  EXPECT_EQ(c.run.seed, 7u);
  EXPECT_DOUBLE_EQ(c.learner.gamma, 0.99);
  EXPECT_EQ(c.learner.hidden, (std::vector<int>{64, 32, 16}));
  EXPECT_DOUBLE_EQ(c.learner.actor_lr, 3e-4);
  EXPECT_DOUBLE_EQ(c.learner.critic_lr, 1.0);
  EXPECT_EQ(c.replay.capacity, 50000);
  EXPECT_EQ(c.replay.min_size, 1000);
  EXPECT_DOUBLE_EQ(c.learner.tau, 0.005);  // untouched keys keep their defaults
}

TEST(ConfigTest, RejectsAnUnknownKeyNamingItAndTheKnownOnes) {
  const std::string e = error_of("[learner]\ngama = 0.9\n");
  EXPECT_THAT(e, HasSubstr("unknown key 'learner.gama'"));
  EXPECT_THAT(e, AllOf(HasSubstr("learner.gamma"), HasSubstr("learner.tau"), HasSubstr("learner.batch_size")));
  EXPECT_THAT(e, Not(HasSubstr("replay.capacity")));  // only the keys of that section
}

TEST(ConfigTest, RejectsAnUnknownSectionListingTheAllowedOnes) {
  const std::string e = error_of("[critic]\nlr = 0.1\n");
  EXPECT_THAT(e, HasSubstr("unknown section [critic]"));
  EXPECT_THAT(e, HasSubstr("run, wrappers, topology, network, actor, replay, learner, security, eval"));
}

TEST(ConfigTest, RejectsAKeyOutsideAnySection) {
  EXPECT_THAT(error_of("gamma = 0.9\n"), HasSubstr("'gamma' must be a [section]"));
}

TEST(ConfigTest, RejectsAWrongTypeNamingTheExpectedType) {
  EXPECT_THAT(error_of("[learner]\nbatch_size = \"big\"\n"),
              AllOf(HasSubstr("learner.batch_size"), HasSubstr("\"big\""), HasSubstr("expected an integer")));
  EXPECT_THAT(error_of("[learner]\nbatch_size = 2.5\n"), HasSubstr("expected an integer"));
  EXPECT_THAT(error_of("[learner]\ngamma = \"high\"\n"),
              AllOf(HasSubstr("learner.gamma"), HasSubstr("expected a finite number")));
  EXPECT_THAT(error_of("[run]\nenv = 3\n"), AllOf(HasSubstr("run.env"), HasSubstr("expected a string")));
  EXPECT_THAT(error_of("[learner]\nhidden = 64\n"), HasSubstr("expected an array of 1 to 8 integers"));
  EXPECT_THAT(error_of("[run]\nseed = -1\n"), HasSubstr("expected an integer >= 0"));
}

TEST(ConfigTest, RejectsAnOutOfRangeValueNamingTheAllowedRange) {
  EXPECT_THAT(error_of("[learner]\ngamma = 1.5\n"),
              AllOf(HasSubstr("learner.gamma"), HasSubstr("1.5"), HasSubstr("out of range"), HasSubstr("[0, 1]")));
  EXPECT_THAT(error_of("[topology]\nactors = 0\n"),
              AllOf(HasSubstr("topology.actors"), HasSubstr("value 0 out of range"), HasSubstr("[1, 256]")));
  EXPECT_THAT(error_of("[learner]\ngamma = nan\n"), HasSubstr("out of range"));  // not finite
  EXPECT_THAT(error_of("[learner]\nhidden = [64, 0]\n"), HasSubstr("element 0 not allowed"));
}

TEST(ConfigTest, RejectsAStringOutsideItsChoicesListingThem) {
  EXPECT_THAT(error_of("[run]\nalgo = \"ppo\"\n"),
              AllOf(HasSubstr("\"ppo\" not allowed"), HasSubstr("\"td3\", \"ddpg\"")));
}

TEST(ConfigTest, RejectsInvalidTomlWithTheLine) {
  EXPECT_THAT(error_of("[learner]\ngamma = = 0.9\n", {}, "broken.toml"),
              AllOf(StartsWith("broken.toml:2:"), HasSubstr("invalid TOML")));
}

TEST(ConfigTest, ErrorsNameTheirOrigin) {
  EXPECT_THAT(error_of("[learner]\ngamma = 2\n", {}, "experiments/fast.toml"), StartsWith("experiments/fast.toml: "));
  EXPECT_THAT(error_of("[nope]\n", {}, "experiments/fast.toml"), StartsWith("experiments/fast.toml: "));
  EXPECT_THAT(error_of("[replay]\ncapacity = 10\nmin_size = 20\n", {}, "experiments/fast.toml"),
              StartsWith("experiments/fast.toml: "));
}

TEST(ConfigTest, LoadConfigNamesTheFileInErrors) {
  const auto path = std::filesystem::temp_directory_path() /
                    ("polyak_config_test_" + std::to_string(::getpid()) + ".toml");
  {
    std::ofstream out(path);
    out << "[learner]\ngamma = -1\n";
  }
  try {
    load_config(path.string());
    ADD_FAILURE() << "expected ConfigError";
  } catch (const ConfigError& e) {
    EXPECT_THAT(e.what(), StartsWith(path.string() + ": key 'learner.gamma'"));
  }
  std::filesystem::remove(path);
  EXPECT_THAT([&] {
    try {
      load_config(path.string());
    } catch (const ConfigError& e) {
      return std::string(e.what());
    }
    return std::string();
  }(), AllOf(StartsWith(path.string()), HasSubstr("cannot open")));
}

TEST(ConfigTest, OverrideSetsANumberInTomlSyntax) {
  RunConfig c;
  apply_override(c, "learner.gamma=0.9", "cli");
  EXPECT_DOUBLE_EQ(c.learner.gamma, 0.9);
  apply_override(c, "learner.hidden=[32, 32]", "cli");
  EXPECT_EQ(c.learner.hidden, (std::vector<int>{32, 32}));
}

TEST(ConfigTest, OverrideTakesABareWordAsAString) {
  RunConfig c;
  apply_override(c, "run.env=MountainCarContinuous-v0", "cli");  // not TOML: no quotes
  EXPECT_EQ(c.run.env, "MountainCarContinuous-v0");
  apply_override(c, "run.algo=\"ddpg\"", "cli");                 // quoted works as well
  EXPECT_EQ(c.run.algo, Algo::kDdpg);
  apply_override(c, "run.runs_dir=/tmp/polyak runs", "cli");
  EXPECT_EQ(c.run.runs_dir, "/tmp/polyak runs");
}

TEST(ConfigTest, OverridesPassedToParseApplyAfterTheFile) {
  const RunConfig c = parse_config("[learner]\ngamma = 0.5\n", "file.toml", {"learner.gamma=0.75"});
  EXPECT_DOUBLE_EQ(c.learner.gamma, 0.75);
}

TEST(ConfigTest, OverrideIsValidatedLikeTheFile) {
  RunConfig c;
  try {
    apply_override(c, "learner.gamma=2", "cli");
    FAIL() << "expected ConfigError";
  } catch (const ConfigError& e) {
    EXPECT_THAT(e.what(), AllOf(HasSubstr("--set learner.gamma=2"), HasSubstr("out of range")));
  }
  EXPECT_THROW(apply_override(c, "learner.gamma=fast", "cli"), ConfigError);  // a string
  EXPECT_DOUBLE_EQ(c.learner.gamma, 0.98);                                     // unchanged
}

TEST(ConfigTest, OverrideRejectsAnUnknownKeyListingTheKnownOnes) {
  RunConfig c;
  try {
    apply_override(c, "learner.gama=0.9", "cli");
    FAIL() << "expected ConfigError";
  } catch (const ConfigError& e) {
    EXPECT_THAT(e.what(), AllOf(HasSubstr("unknown key 'learner.gama'"), HasSubstr("learner.gamma"),
                                HasSubstr("replay.capacity")));
  }
}

TEST(ConfigTest, OverrideRejectsAnAssignmentWithoutEquals) {
  RunConfig c;
  EXPECT_THROW(apply_override(c, "learner.gamma", "cli"), ConfigError);
  EXPECT_THROW(apply_override(c, "=0.9", "cli"), ConfigError);
}

TEST(ConfigTest, RefusesARateLimiterThatWouldDeadlock) {
  // send_batch 16 x spi 256 + per-shard batch 256, halved: 2176 samples needed.
  const std::string e = error_of("[replay]\nerror_buffer = 1\n");
  EXPECT_THAT(e, HasSubstr("replay.error_buffer (1)"));
  EXPECT_THAT(e, HasSubstr("block each other forever"));
  EXPECT_THAT(e, HasSubstr("at least 2176"));
}

TEST(ConfigTest, AOneSidedOrAbsentLimiterCannotDeadlock) {
  // Inserts never wait with rate_limit "learner" or "off": any buffer is fine.
  EXPECT_EQ(error_of("[replay]\nerror_buffer = 1\nrate_limit = \"learner\"\n"), "");
  EXPECT_EQ(error_of("[replay]\nerror_buffer = 1\nrate_limit = \"off\"\n"), "");
  EXPECT_THAT(error_of("[replay]\nrate_limit = \"actors\"\n"),
              AllOf(HasSubstr("replay.rate_limit"), HasSubstr("both"), HasSubstr("learner"), HasSubstr("off")));
}

TEST(ConfigTest, AcceptsTheSmallestDeadlockFreeErrorBuffer) {
  // Inserts of 1, samples of 256, spi 256: (1 x 256 + 256) / 2 = 256.
  const std::string base = "[actor]\nsend_batch = 1\n[replay]\nerror_buffer = ";
  EXPECT_EQ(error_of(base + "256\n"), "");
  EXPECT_THAT(error_of(base + "255.5\n"), HasSubstr("at least 256"));
}

TEST(ConfigTest, RefusesAnErrorBufferThatDeadlocksBeforeMinSize) {
  // spi 1, inserts of 8, samples of 1: (8 * 1 + 1) / 2 = 4.5 would do once sampling runs,
  // but with 9 of min_size 10 stored an insert of 8 would make diff 17 > 10 + 4.5 while no
  // sample may run yet: both wait forever. The buffer must cover (8 - 1) * 1 = 7.
  const std::string text =
      "[actor]\nsend_batch = 8\n"
      "[learner]\nbatch_size = 1\n"
      "[replay]\nsamples_per_insert = 1\nmin_size = 10\ncapacity = 100\nerror_buffer = 4.5\n";
  EXPECT_THAT(error_of(text), AllOf(HasSubstr("replay.error_buffer (4.5)"), HasSubstr("min_size"),
                                    HasSubstr("at least 7")));
}

TEST(ConfigTest, DerivedErrorBufferIsDeadlockFree) {
  const RunConfig c = parse_config("", "defaults.toml");
  EXPECT_DOUBLE_EQ(c.effective_error_buffer(), 8704);  // 4 x (16 x 256 + 256) / 2
}

TEST(ConfigTest, RefusesMinSizeAboveCapacity) {
  EXPECT_THAT(error_of("[replay]\ncapacity = 5000\nmin_size = 6000\n"),
              HasSubstr("replay.min_size (6000) must not exceed replay.capacity (5000)"));
}

TEST(ConfigTest, RefusesABatchSmallerThanTheShardCount) {
  EXPECT_THAT(error_of("[topology]\nshards = 4\n[learner]\nbatch_size = 3\n"),
              HasSubstr("learner.batch_size (3) must be at least topology.shards (4)"));
}

TEST(ConfigTest, RefusesASharedEncoderWithoutAnActorChainOrForDqn) {
  const std::string encoder = "[learner]\nencoder_layers = [\"conv2d(4, kernel 3)\", \"flatten\"]\n";
  EXPECT_THAT(error_of(encoder), HasSubstr("learner.encoder_layers needs learner.actor_layers"));
  EXPECT_THAT(error_of("[run]\nalgo = \"dqn\"\n" + encoder + "actor_layers = [\"dense(out)\"]\n"),
              HasSubstr("learner.encoder_layers: run.algo dqn has no critic to train a shared encoder"));
}

TEST(ConfigTest, RefusesMoreRandomStepsThanTheWholeRun) {
  EXPECT_THAT(error_of("[run]\ntotal_env_steps = 5000\n"), HasSubstr("actor.random_steps (10000) exceeds"));
}

TEST(ConfigTest, SplitsReplayAndBatchOverShards) {
  const RunConfig c = parse_config(
      "[topology]\nshards = 3\n[learner]\nbatch_size = 10\n[replay]\ncapacity = 1000\nmin_size = 100\n", "t.toml");
  EXPECT_EQ(c.shard_capacity(), 334);  // ceil(1000 / 3)
  EXPECT_EQ(c.shard_min_size(), 34);   // ceil(100 / 3)
  EXPECT_EQ(c.shard_batch(0), 4);      // 10 = 4 + 3 + 3
  EXPECT_EQ(c.shard_batch(1), 3);
  EXPECT_EQ(c.shard_batch(2), 3);
}

TEST(ConfigTest, ToTomlReparsesToAnEqualConfig) {
  const RunConfig original = parse_config(R"(
[run]
name = "round-trip"
env = "MountainCarContinuous-v0"
algo = "ddpg"
seed = 123456789
total_env_steps = 30000
[wrappers]
action_repeat = 2
resize = [40, 30]
frame_stack = 3
[topology]
actors = 3
shards = 2
[network]
transport = "tcp"
base_port = 5600
[actor]
send_batch = 8
noise = "ou"
noise_sigma = 0.3
noise_dt = 0.05
[replay]
capacity = 12345
min_size = 1001
samples_per_insert = 0.1
error_buffer = 250.5
[learner]
gamma = 0.995
tau = 0.001
batch_size = 100
hidden = [7, 11, 13]
actor_lr = 1e-4
metrics_every_s = 0.25
[eval]
every_env_steps = 777
episodes = 3
)", "original.toml");
  const std::string text = to_toml(original);
  const RunConfig again = parse_config(text, "round-trip.toml");
  EXPECT_EQ(to_toml(again), text);
  EXPECT_EQ(again.run.name, "round-trip");
  EXPECT_EQ(again.run.seed, 123456789u);
  EXPECT_EQ(again.network.transport, Transport::kTcp);
  EXPECT_EQ(again.actor.noise, NoiseKind::kOu);
  EXPECT_EQ(again.replay.min_size, 1001);
  EXPECT_EQ(again.learner.hidden, (std::vector<int>{7, 11, 13}));
  // Reals print with 17 significant digits: they come back bit for bit.
  EXPECT_EQ(again.replay.samples_per_insert, original.replay.samples_per_insert);
  EXPECT_EQ(again.learner.gamma, original.learner.gamma);
  EXPECT_EQ(again.learner.actor_lr, original.learner.actor_lr);
  EXPECT_EQ(again.actor.noise_dt, original.actor.noise_dt);
  EXPECT_EQ(again.replay.error_buffer, 250.5);
  EXPECT_EQ(again.wrappers.action_repeat, 2);
  EXPECT_EQ(again.wrappers.resize, (std::vector<int>{40, 30}));
  EXPECT_EQ(again.wrappers.frame_stack, 3);
}

TEST(ConfigTest, WrapperKeysDefaultToNoneAndBadValuesNameTheKeyAndWhatIsAllowed) {
  const RunConfig defaults = parse_config("", "empty.toml");
  EXPECT_EQ(defaults.wrappers.action_repeat, 1);
  EXPECT_FALSE(defaults.wrappers.grayscale);
  EXPECT_TRUE(defaults.wrappers.resize.empty());
  EXPECT_EQ(defaults.wrappers.frame_stack, 1);
  EXPECT_TRUE(parse_config("[wrappers]\ngrayscale = true\nresize = []\n", "w.toml").wrappers.grayscale);
  EXPECT_THAT(error_of("[wrappers]\naction_repeat = 0\n"), AllOf(HasSubstr("wrappers.action_repeat"), HasSubstr("[1, 1000]")));
  EXPECT_THAT(error_of("[wrappers]\nframe_stack = 65\n"), AllOf(HasSubstr("wrappers.frame_stack"), HasSubstr("[1, 64]")));
  const std::string allowed = "[] (none) or [height, width], each an integer in [1, 4096]";
  EXPECT_THAT(error_of("[wrappers]\nresize = [84]\n"), AllOf(HasSubstr("wrappers.resize"), HasSubstr(allowed)));
  EXPECT_THAT(error_of("[wrappers]\nresize = [84, 0]\n"), AllOf(HasSubstr("element 0 not allowed"), HasSubstr(allowed)));
  EXPECT_THAT(error_of("[wrappers]\nresize = 84\n"), HasSubstr(allowed));
  EXPECT_THAT(error_of("[wrappers]\ngrayscale = 1\n"), HasSubstr("wrappers.grayscale"));
}

TEST(ConfigTest, ReplayKeysOfPrioritizedReplayAndNStepReturnsAreRead) {
  const RunConfig c = parse_config(
      "[replay]\nselector = \"prioritized\"\npriority_exponent = 0.7\nimportance_exponent = 0.5\nn_step = 3\n"
      "routing = \"by_actor\"\ndurability = \"fsync\"\n",
      "per.toml");
  EXPECT_EQ(c.replay.selector, SelectorKind::kPrioritized);
  EXPECT_DOUBLE_EQ(c.replay.priority_exponent, 0.7);
  EXPECT_DOUBLE_EQ(c.replay.importance_exponent, 0.5);
  EXPECT_EQ(c.replay.n_step, 3);
  EXPECT_EQ(c.replay.routing, Routing::kByActor);
  EXPECT_EQ(c.replay.durability, Durability::kFsync);
  EXPECT_EQ(RunConfig{}.replay.durability, Durability::kOs);  // the default journals before acknowledging
}

TEST(ConfigTest, RefusesUnknownSelectorsRoutingsAndDurabilitiesNamingTheChoices) {
  EXPECT_THAT(error_of("[replay]\nselector = \"lifo\"\n"),
              AllOf(HasSubstr("replay.selector"), HasSubstr("\"uniform\", \"prioritized\"")));
  EXPECT_THAT(error_of("[replay]\nrouting = \"random\"\n"), HasSubstr("\"round_robin\", \"by_actor\""));
  EXPECT_THAT(error_of("[replay]\ndurability = \"disk\"\n"), HasSubstr("\"none\", \"os\", \"fsync\""));
  EXPECT_THAT(error_of("[replay]\nn_step = 0\n"), HasSubstr("replay.n_step"));
  EXPECT_THAT(error_of("[actor]\nnoise = \"pink\"\n"),
              AllOf(HasSubstr("actor.noise"), HasSubstr("\"pink\""), HasSubstr("\"gaussian\", \"ou\", \"none\"")));
  EXPECT_THAT(error_of("[run]\nalgo = 3\n"), AllOf(HasSubstr("run.algo"), HasSubstr("expected a string")));
}

// Every name of every enum key is read into its value and written back as that name: the
// names table (common/config_enums.h) is the only spelling, in both directions.
TEST(ConfigTest, EveryEnumNameRoundTrips) {
  const auto round_trips = [](const std::string& key, const auto& names, const auto& member) {
    for (const auto name : names) {
      RunConfig c;
      apply_override(c, key + "=\"" + std::string(name) + "\"", "cli");
      EXPECT_EQ(name_of(member(c)), name) << key;
      EXPECT_THAT(to_toml(c), HasSubstr(key.substr(key.find('.') + 1) + " = \"" + std::string(name) + "\"")) << key;
    }
  };
  round_trips("run.algo", EnumNames<Algo>::names, [](const RunConfig& c) { return c.run.algo; });
  round_trips("network.transport", EnumNames<Transport>::names, [](const RunConfig& c) { return c.network.transport; });
  round_trips("actor.noise", EnumNames<NoiseKind>::names, [](const RunConfig& c) { return c.actor.noise; });
  round_trips("replay.rate_limit", EnumNames<RateLimit>::names, [](const RunConfig& c) { return c.replay.rate_limit; });
  round_trips("replay.selector", EnumNames<SelectorKind>::names, [](const RunConfig& c) { return c.replay.selector; });
  round_trips("replay.routing", EnumNames<Routing>::names, [](const RunConfig& c) { return c.replay.routing; });
  round_trips("replay.durability", EnumNames<Durability>::names, [](const RunConfig& c) { return c.replay.durability; });
  EXPECT_EQ(parse_enum<Algo>("TD3"), std::nullopt);  // names are case-sensitive, as TOML strings are
}

TEST(ConfigTest, RefusesRoutingByActorWithFewerActorsThanShards) {
  // A shard no actor writes to stays below min_size, and every batch waits on it forever.
  const std::string e = error_of("[topology]\nactors = 1\nshards = 2\n[replay]\nrouting = \"by_actor\"\n");
  EXPECT_THAT(e, AllOf(HasSubstr("by_actor"), HasSubstr("1 actors and 2 shards")));
}

TEST(ConfigTest, TensorBoardEventsAreOnByDefaultAndCanBeTurnedOff) {
  EXPECT_TRUE(parse_config("", "empty.toml").learner.tensorboard);
  EXPECT_FALSE(parse_config("[learner]\ntensorboard = false\n", "off.toml").learner.tensorboard);
  EXPECT_FALSE(parse_config("", "cli", {"learner.tensorboard=false"}).learner.tensorboard);
  EXPECT_THAT(error_of("[learner]\ntensorboard = \"no\"\n"),
              AllOf(HasSubstr("learner.tensorboard"), HasSubstr("expected true or false")));
  EXPECT_THAT(error_of("[learner]\ntensorboard = 0\n"), HasSubstr("learner.tensorboard"));
  RunConfig off;
  off.learner.tensorboard = false;
  EXPECT_FALSE(parse_config(to_toml(off), "round-trip.toml").learner.tensorboard);  // to_toml writes it
}

TEST(ConfigTest, ToTomlEscapesStrings) {
  RunConfig c;
  c.run.env = "say \"hi\"";  // a free-form string (run.name allows no quotes: ConfigRunNameTest)
  c.run.runs_dir = "C:\\runs\\new";  // a backslash must not become an escape sequence
  const RunConfig again = parse_config(to_toml(c), "escaped.toml");
  EXPECT_EQ(again.run.env, "say \"hi\"");
  EXPECT_EQ(again.run.runs_dir, "C:\\runs\\new");
}

TEST(ConfigTest, ToTomlDocumentsEveryKey) {
  const std::string text = to_toml(RunConfig{});
  EXPECT_THAT(text, HasSubstr("[replay]\n# transitions stored (whole run, split over shards)"));
  EXPECT_THAT(text, HasSubstr("# discount factor (a finite number in [0, 1])\ngamma = 0.98\n"));
}

TEST(ConfigTest, RealsPrintAsTheShortestTextThatReadsBackAsTheSameDouble) {
  RunConfig c;
  c.learner.sac_temperature_lr = 3e-4;  // 0.00029999999999999997 at 17 digits
  c.learner.tau = 0.1 + 0.2;             // 0.30000000000000004: needs all 17
  c.replay.max_abs_reward = 300000;      // a whole number stays a TOML float
  c.actor.noise_dt = 1e-6;
  c.replay.error_buffer = 1e12;          // much longer in fixed notation: 1e+12
  c.actor.noise_sigma_per_actor = {0.1, 0.7};
  c.topology.actors = 2;
  const std::string text = to_toml(c);
  EXPECT_THAT(text, HasSubstr("sac_temperature_lr = 0.0003\n"));
  EXPECT_THAT(text, HasSubstr("tau = 0.30000000000000004\n"));
  EXPECT_THAT(text, HasSubstr("max_abs_reward = 300000.0\n"));
  EXPECT_THAT(text, HasSubstr("noise_dt = 0.000001\n"));
  EXPECT_THAT(to_toml(RunConfig{}), HasSubstr("max_abs_obs = 0.0\n"));
  EXPECT_THAT(text, HasSubstr("noise_sigma_per_actor = [0.1, 0.7]\n"));
  EXPECT_THAT(text, HasSubstr("error_buffer = 1e+12\n"));
  const RunConfig again = parse_config(text, "again.toml");
  EXPECT_EQ(again.learner.sac_temperature_lr, c.learner.sac_temperature_lr);
  EXPECT_EQ(again.learner.tau, c.learner.tau);
  EXPECT_EQ(again.replay.max_abs_reward, c.replay.max_abs_reward);
  EXPECT_EQ(again.actor.noise_dt, c.actor.noise_dt);
  EXPECT_EQ(again.replay.error_buffer, c.replay.error_buffer);
  EXPECT_EQ(again.actor.noise_sigma_per_actor, c.actor.noise_sigma_per_actor);
}

}  // namespace
}  // namespace polyak

namespace polyak {
namespace {

// run.name is one path component of plain characters: never a path of its own, nothing that
// breaks a log line or a terminal.
TEST(ConfigRunNameTest, RefusesSeparatorsDotsAndControlCharactersNamingTheAllowedOnes) {
  // As TOML strings: a newline, a tab, BEL and ESC written as escapes.
  for (const std::string bad : {"a\\nb", "a\\tb", "../x", "a/b", "..", ".hidden", "bell\\u0007", "esc\\u001b[31m", "a b"}) {
    const std::string e = error_of("", {"run.name=\"" + bad + "\""});
    EXPECT_THAT(e, AllOf(HasSubstr("run.name"), HasSubstr("letters, digits, '-', '_' and '.'"))) << "for " << bad;
  }
  EXPECT_THAT(error_of("", {"run.name=\"a\\nb\""}), HasSubstr("character 0x0A at position 1"));
  EXPECT_EQ(error_of("", {"run.name=pendulum-td3_s1.v2"}), "");
  EXPECT_EQ(error_of("", {"run.name=\"\""}), "");  // empty: a derived name
}

// A 100 KB value is quoted by its start and its size, not echoed whole.
TEST(ConfigClipTest, AHugeOverrideValueIsClippedInTheError) {
  const std::string huge(100 * 1024, 'x');
  const std::string e = error_of("", {"learner.gamma=" + huge});
  EXPECT_THAT(e, HasSubstr("learner.gamma"));
  EXPECT_THAT(e, HasSubstr("... (102400 bytes)"));
  EXPECT_LT(e.size(), 600u) << e.substr(0, 300);
  EXPECT_THAT(error_of("", {huge + "=1"}), HasSubstr("... (102400 bytes)"));  // a huge key too
  EXPECT_EQ(clip_for_message("short"), "short");
  EXPECT_EQ(clip_for_message(std::string(81, 'y')), std::string(80, 'y') + "... (81 bytes)");
}

TEST(ConfigSacTest, SacKeysDefaultToStableBaselines3sAutomaticTemperature) {
  const RunConfig c = parse_config("[run]\nalgo = \"sac\"\n", "sac.toml");
  EXPECT_EQ(c.run.algo, Algo::kSac);
  EXPECT_EQ(c.learner.sac_init_temperature, 1.0);
  EXPECT_TRUE(c.learner.sac_learn_temperature);
  EXPECT_FALSE(c.learner.sac_target_entropy.has_value());  // "auto": -action_dim
  EXPECT_EQ(c.learner.sac_temperature_lr, 3e-4);
}

TEST(ConfigSacTest, TargetEntropyIsAutoOrANumberAndRoundTripsThroughToToml) {
  const RunConfig fixed = parse_config("[learner]\nsac_target_entropy = -2.5\nsac_learn_temperature = false\n"
                                       "sac_init_temperature = 0.2\nsac_temperature_lr = 1e-3\n", "sac.toml");
  ASSERT_TRUE(fixed.learner.sac_target_entropy.has_value());
  EXPECT_EQ(*fixed.learner.sac_target_entropy, -2.5);
  const RunConfig again = parse_config(to_toml(fixed), "again.toml");
  EXPECT_EQ(again.learner.sac_target_entropy, fixed.learner.sac_target_entropy);
  EXPECT_FALSE(again.learner.sac_learn_temperature);
  EXPECT_EQ(again.learner.sac_init_temperature, 0.2);
  EXPECT_EQ(again.learner.sac_temperature_lr, 1e-3);
  const RunConfig integer = parse_config("[learner]\nsac_target_entropy = -3\n", "sac.toml");
  EXPECT_EQ(integer.learner.sac_target_entropy, -3.0);
  const RunConfig automatic = parse_config("[learner]\nsac_target_entropy = \"auto\"\n", "sac.toml");
  EXPECT_FALSE(automatic.learner.sac_target_entropy.has_value());
  EXPECT_NE(to_toml(automatic).find("sac_target_entropy = \"auto\""), std::string::npos);
}

TEST(ConfigSacTest, BadSacValuesNameTheKeyAndWhatIsAllowed) {
  EXPECT_THAT(error_of("[learner]\nsac_init_temperature = 0\n"),
              AllOf(HasSubstr("learner.sac_init_temperature"), HasSubstr("out of range"), HasSubstr("[1e-08, 10000]")));
  EXPECT_THAT(error_of("[learner]\nsac_init_temperature = -1\n"), HasSubstr("learner.sac_init_temperature"));
  EXPECT_THAT(error_of("[learner]\nsac_temperature_lr = 2\n"),
              AllOf(HasSubstr("learner.sac_temperature_lr"), HasSubstr("[0, 1]")));
  EXPECT_THAT(error_of("[learner]\nsac_target_entropy = \"high\"\n"),
              AllOf(HasSubstr("learner.sac_target_entropy"), HasSubstr("\"auto\" or a finite number in [-10000, 10000]")));
  EXPECT_THAT(error_of("[learner]\nsac_target_entropy = 1e9\n"),
              AllOf(HasSubstr("learner.sac_target_entropy"), HasSubstr("out of range")));
  EXPECT_THAT(error_of("[learner]\nsac_target_entropy = nan\n"), HasSubstr("out of range"));
  EXPECT_THAT(error_of("[learner]\nsac_learn_temperature = 1\n"),
              AllOf(HasSubstr("learner.sac_learn_temperature"), HasSubstr("expected true or false")));
}

}  // namespace
}  // namespace polyak

namespace polyak {
namespace {

TEST(ConfigNoiseSpreadTest, ActorsSpreadTheNoiseScaleAsApeXSpreadsEpsilon) {
  // sigma_i = 0.4^(1 + 7 i / (N - 1)) (Horgan et al. 2018): actor 0 keeps 0.4, the last 0.4^8.
  const RunConfig c = parse_config("[topology]\nactors = 3\n[actor]\nnoise_sigma = 0.4\nnoise_sigma_spread = 7\n", "spread.toml");
  EXPECT_DOUBLE_EQ(c.noise_sigma(0), 0.4);
  EXPECT_DOUBLE_EQ(c.noise_sigma(1), std::pow(0.4, 4.5));
  EXPECT_DOUBLE_EQ(c.noise_sigma(2), std::pow(0.4, 8.0));
  // One actor, or no spread: everybody uses noise_sigma.
  EXPECT_DOUBLE_EQ(parse_config("[topology]\nactors = 1\n[actor]\nnoise_sigma = 0.4\nnoise_sigma_spread = 7\n", "one.toml").noise_sigma(0), 0.4);
  const RunConfig flat = parse_config("[topology]\nactors = 3\n[actor]\nnoise_sigma = 0.4\n", "flat.toml");
  EXPECT_DOUBLE_EQ(flat.noise_sigma(2), 0.4);
  EXPECT_EQ(RunConfig{}.actor.noise_sigma_spread, 0.0);
}

TEST(ConfigNoiseSpreadTest, RefusesASpreadBesidePerActorScalesOrOfASigmaAboveOne) {
  EXPECT_THAT(error_of("[topology]\nactors = 2\n[actor]\nnoise_sigma_spread = 7\nnoise_sigma_per_actor = [0.1, 0.2]\n"),
              AllOf(HasSubstr("actor.noise_sigma_spread"), HasSubstr("actor.noise_sigma_per_actor"), HasSubstr("give one")));
  EXPECT_THAT(error_of("[actor]\nnoise_sigma = 1.5\nnoise_sigma_spread = 7\n"),
              AllOf(HasSubstr("actor.noise_sigma_spread needs actor.noise_sigma in (0, 1]"), HasSubstr("1.5")));
  EXPECT_THAT(error_of("[actor]\nnoise_sigma_spread = -1\n"), AllOf(HasSubstr("actor.noise_sigma_spread"), HasSubstr("[0, 100]")));
}

}  // namespace
}  // namespace polyak
