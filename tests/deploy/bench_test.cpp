// `polyak bench`: the rates are measured (positive, finite) and the run's figures follow
// from them and the config by their definitions.
#include "deploy/bench.h"

#include <gtest/gtest.h>

#include <cmath>
#include <stdexcept>
#include <string>

namespace polyak::deploy {
namespace {

TEST(BenchTest, RunFiguresFollowFromTheRatesAndTheConfig) {
  RunConfig c = parse_config(R"(
[run]
env = "Pendulum-v1"
total_env_steps = 5000
[topology]
actors = 2
[actor]
random_steps = 1000
[replay]
min_size = 1000
samples_per_insert = 64
[learner]
hidden = [16, 16]
batch_size = 32
)", "bench.toml");
  const BenchResult r = bench_config(c, 0.1, -1);
  EXPECT_GT(r.updates_per_s, 0);
  EXPECT_GT(r.env_steps_per_s, 0);
  EXPECT_TRUE(std::isfinite(r.updates_per_s) && std::isfinite(r.env_steps_per_s));
  EXPECT_EQ(r.run_updates, (5000 - 1000) * 64 / 32);  // two updates per env step after min_size
  EXPECT_DOUBLE_EQ(r.learner_s, double(r.run_updates) / r.updates_per_s);
  EXPECT_DOUBLE_EQ(r.actors_s, 5000.0 / (2 * r.env_steps_per_s));
  const std::string report = format_bench(c, r);
  EXPECT_NE(report.find("Pendulum-v1 td3, networks 16-16, batch 32"), std::string::npos) << report;
  EXPECT_NE(report.find("8000 updates"), std::string::npos) << report;
}

// The report names what the networks are made of: a chain beside an MLP names the MLP's
// sizes, and a shared encoder is said.
TEST(BenchTest, TheReportNamesChainsMlpsAndASharedEncoder) {
  const BenchResult r{.updates_per_s = 10, .env_steps_per_s = 100};
  const RunConfig chain_and_mlp = parse_config(R"toml(
[learner]
hidden = [16, 8]
actor_layers = ["dense(16)", "relu", "dense(out)", "tanh"]
)toml", "bench.toml");
  EXPECT_NE(format_bench(chain_and_mlp, r).find("networks of 4 (actor) and 0 (critic) layers, the others MLPs 16-8, batch"),
            std::string::npos)
      << format_bench(chain_and_mlp, r);
  const RunConfig encoder = parse_config(R"toml(
[learner]
encoder_layers = ["dense(8)", "relu"]
actor_layers = ["dense(out)", "tanh"]
critic_layers = ["dense(8)", "relu", "dense(out)"]
)toml", "bench.toml");
  EXPECT_NE(format_bench(encoder, r).find("networks of 2 (actor) and 3 (critic) layers on a shared encoder of 2 layers, batch"),
            std::string::npos)
      << format_bench(encoder, r);
}

// A network that cannot be built is a config error naming the layer, as `polyak train` says
// it, not an exception escaping the measuring thread (which would terminate the process).
TEST(BenchTest, RefusesNetworksThatDoNotFitAsAConfigError) {
  RunConfig c = parse_config(R"toml(
[run]
env = "Pendulum-v1"
[learner]
actor_layers = ["dense(16)", "relu", "dense(out)"]
)toml", "bench.toml");
  try {
    (void)bench_config(c, 0.05, -1);
    FAIL() << "expected a ConfigError";
  } catch (const ConfigError& e) {
    EXPECT_NE(std::string(e.what()).find("learner layers: "), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("must end in tanh"), std::string::npos) << e.what();
  }
}

TEST(BenchTest, RefusesANonPositiveDuration) {
  EXPECT_THROW(bench_config(RunConfig{}, 0.0, -1), std::invalid_argument);
}

}  // namespace
}  // namespace polyak::deploy
