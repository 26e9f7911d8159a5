// A run spread over hosts (deploy/node.h, deploy/slurm/slurm.h) without a cluster: the
// rendezvous file and its refusals, actor ids, the job script `polyak slurm` writes, and what
// it refuses before submitting anything. The runs themselves: tests/slurm/ and tests/netns/.
#include "deploy/node.h"

#include <gtest/gtest.h>
#include <sys/stat.h>

#include <fstream>
#include <string>
#include <vector>

#include "common/config.h"
#include "deploy/slurm/slurm.h"
#include "tests/support/files.h"

namespace polyak::deploy {
namespace {
namespace fs = std::filesystem;
using test::slurp;
using polyak::TempDir;

Endpoints two_shards() {
  return {"tcp://10.0.0.1:5600", "tcp://10.0.0.1:5601", {"tcp://10.0.0.1:5602", "tcp://10.0.0.1:5603"}};
}

// The ConfigError message of `f`, "" when it does not throw one.
template <typename F>
std::string config_error(F f) {
  try {
    f();
  } catch (const ConfigError& e) {
    return e.what();
  }
  return "";
}

std::string parse_actor_ids_error(const std::string& text, int count) {
  return config_error([&] { (void)parse_actor_ids(text, count); });
}

TEST(RendezvousTest, WhatIsWrittenIsReadBackAndNoneIsNullopt) {
  TempDir dir;
  EXPECT_FALSE(read_rendezvous(dir.path(), 2).has_value());
  write_rendezvous(dir.path(), {"4711", two_shards()});
  const auto r = read_rendezvous(dir.path(), 2);
  ASSERT_TRUE(r.has_value());
  EXPECT_EQ(r->job, "4711");
  EXPECT_EQ(r->endpoints.weights, "tcp://10.0.0.1:5600");
  EXPECT_EQ(r->endpoints.episodes, "tcp://10.0.0.1:5601");
  EXPECT_EQ(r->endpoints.shard_list(), "tcp://10.0.0.1:5602,tcp://10.0.0.1:5603");
  write_rendezvous(dir.path(), {"4712", two_shards()});  // replaced, not appended
  EXPECT_EQ(read_rendezvous(dir.path(), 2)->job, "4712");
}

TEST(RendezvousTest, AMalformedFileIsRefusedNamingTheFileAndTheKey) {
  TempDir dir;
  const fs::path path = rendezvous_path(dir.path());
  const auto with = [&](const std::string& text) {
    std::ofstream(path) << text;
    return config_error([&] { (void)read_rendezvous(dir.path(), 1); });
  };
  const std::string good_rest = "episodes = 'tcp://h:2'\nshards = ['tcp://h:3']\n";
  EXPECT_NE(with("not toml [").find(path.string() + ": not a rendezvous file"), std::string::npos);
  EXPECT_NE(with("job = '1'\nweights = 'http://h:1'\n" + good_rest).find("weights must be tcp://HOST:PORT"), std::string::npos);
  EXPECT_NE(with("job = '1'\nweights = 'tcp://h:70000'\n" + good_rest).find("weights must be"), std::string::npos);
  EXPECT_NE(with("job = '1'\nweights = 'tcp://h:'\n" + good_rest).find("weights must be"), std::string::npos);
  EXPECT_NE(with("weights = 'tcp://h:1'\n" + good_rest).find("job must be a string"), std::string::npos);
  EXPECT_NE(with("job = '1'\nweights = 'tcp://h:1'\nepisodes = 'tcp://h:2'\nshards = ['tcp://h:3', 'tcp://h:4']\n")
                .find("shards must list the run's 1 shard endpoints"),
            std::string::npos);
  EXPECT_NE(with("job = '1'\nweights = 'tcp://h:1'\nepisodes = 'tcp://h:2'\nshards = [3]\n").find("every entry must be"),
            std::string::npos);
  EXPECT_EQ(with("job = '1'\nweights = 'tcp://h:1'\n" + good_rest), "");
}

TEST(ActorIdsTest, ListsAndRangesWithinTheRunsActors) {
  EXPECT_EQ(parse_actor_ids("0,2-3", 4), (std::vector<int>{0, 2, 3}));
  EXPECT_NE(parse_actor_ids_error("4", 4).find("actor 4 does not exist; the run has 4 (topology.actors), ids 0 to 3"),
            std::string::npos);
  EXPECT_NE(parse_actor_ids_error("a-b", 4).find("--actors a-b: "), std::string::npos);
  EXPECT_NE(parse_actor_ids_error("", 4).find("--actors"), std::string::npos);
}

TEST(SlurmScriptTest, AHeterogeneousJobWithTheServingTaskFirstAndTheActorsOnTheirNodes) {
  SlurmJobOptions job;
  job.actor_nodes = 3;
  job.server_cpus = 4;
  job.actor_cpus = 2;
  job.host = "10.1.2.3";
  const std::string s = slurm_job_script("/shared/runs/r1", "/opt/polyak/bin/polyak", "polyak-r1", job,
                                         {"--partition=cpu", "--time=4:00:00"});
  EXPECT_EQ(s.rfind("#!/bin/bash\n", 0), 0u);
  const size_t het = s.find("#SBATCH hetjob\n");
  ASSERT_NE(het, std::string::npos);
  const std::string first = s.substr(0, het), second = s.substr(het);
  EXPECT_NE(first.find("#SBATCH --nodes=1\n#SBATCH --ntasks=1\n#SBATCH --cpus-per-task=4\n"), std::string::npos);
  EXPECT_NE(second.find("#SBATCH --nodes=3\n#SBATCH --ntasks-per-node=1\n#SBATCH --cpus-per-task=2\n"), std::string::npos);
  for (const std::string& part : {first, second}) {  // the user's options go to both components
    EXPECT_NE(part.find("#SBATCH --partition=cpu\n#SBATCH --time=4:00:00\n"), std::string::npos);
  }
  EXPECT_NE(first.find("#SBATCH --output=/shared/runs/r1/logs/slurm-%j.out\n"), std::string::npos);
  EXPECT_NE(s.find("\nexec /opt/polyak/bin/polyak slurm-job /shared/runs/r1 --actor-nodes 3 --server-cpus 4 --actor-cpus 2 "
                   "--host 10.1.2.3\n"),
            std::string::npos);
}

TEST(SlurmScriptTest, WhatAScriptLineCannotCarryIsRefused) {
  const SlurmJobOptions job;
  const auto refusal = [&](const std::string& run, const std::vector<std::string>& args) {
    return config_error([&] { (void)slurm_job_script(run, "/bin/polyak", "polyak-x", job, args); });
  };
  EXPECT_NE(refusal("/runs/a b", {}).find("the run directory '/runs/a b' has a character a job script line cannot carry (a blank"),
            std::string::npos);
  EXPECT_NE(refusal("/runs/100%", {}).find("(%)"), std::string::npos);
  EXPECT_NE(refusal("/runs/r", {"--time=1\n#SBATCH --x"}).find("--sbatch-arg"), std::string::npos);
  EXPECT_NE(refusal("/runs/r", {"--comment=a;rm"}).find("(;)"), std::string::npos);
  EXPECT_NE(refusal("/runs/r", {"partition=cpu"}).find("is not an sbatch option (--name=value)"), std::string::npos);
  EXPECT_EQ(refusal("/runs/r", {"--partition=cpu", "-N1"}), "");
}

class SlurmSubmitTest : public ::testing::Test {
 protected:
  SlurmOptions options(const std::string& name) const {
    SlurmOptions o;
    o.train.config_path = std::string(POLYAK_SOURCE_DIR) + "/deploy/configs/pendulum-td3.toml";
    o.train.overrides = {"run.runs_dir=" + (dir_.path() / "runs").string(), "run.name=" + name};
    o.submit = false;
    return o;
  }
  TempDir dir_;
};

TEST_F(SlurmSubmitTest, TheRunIsLaidOutWithItsOwnKeysAndNothingIsSubmittedWithoutSubmit) {
  ASSERT_EQ(slurm_submit(options("a")), 0);
  const fs::path run = dir_.path() / "runs" / "a";
  const RunConfig config = load_config((run / "config.toml").string());
  EXPECT_TRUE(config.security.curve);
  EXPECT_EQ(config.network.transport, Transport::kTcp);
  EXPECT_EQ(config.security.client_key, (run / "keys" / "client.key").string());
  EXPECT_EQ(config.security.allowed_clients, (run / "keys" / "allowed").string());
  for (const char* secret : {"server.key", "client.key"}) {
    struct stat st {};
    ASSERT_EQ(::stat((run / "keys" / secret).c_str(), &st), 0);
    EXPECT_EQ(st.st_mode & 0777, 0600u) << secret;
  }
  EXPECT_EQ(slurp(run / "keys" / "allowed" / "client.pub"), slurp(run / "keys" / "client.pub"));
  EXPECT_NE(slurp(run / "slurm" / "job.sh").find("slurm-job " + run.string()), std::string::npos);
  EXPECT_FALSE(fs::exists(rendezvous_path(run)));
}

TEST_F(SlurmSubmitTest, RefusalsLeaveNoDirectoryAndAnExistingRunIsNotTouched) {
  auto o = options("b");
  o.actor_nodes = 3;  // pendulum-td3.toml has 2 actors
  EXPECT_EQ(slurm_submit(o), 2);
  EXPECT_FALSE(fs::exists(dir_.path() / "runs" / "b"));
  ASSERT_EQ(slurm_submit(options("c")), 0);
  const std::string config = slurp(dir_.path() / "runs" / "c" / "config.toml");
  EXPECT_EQ(slurm_submit(options("c")), 2);  // already holds a run
  EXPECT_EQ(slurp(dir_.path() / "runs" / "c" / "config.toml"), config);
  SlurmOptions resume;
  resume.train.resume_dir = dir_.path().string();  // no job script there
  resume.submit = false;
  EXPECT_EQ(slurm_submit(resume), 2);
}

TEST_F(SlurmSubmitTest, ANodeRefusesADirectoryWithoutARun) {
  NodeOptions o;
  o.run_dir = dir_.path().string();
  o.serve = true;
  o.job = "1";
  EXPECT_EQ(run_node(o), 2);
  o.serve = false;
  o.actors = {0};
  EXPECT_EQ(run_node(o), 2);
}

}  // namespace
}  // namespace polyak::deploy
