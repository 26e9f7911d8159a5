// ledger_audit RUN: after a run with actor.ack_ledger = true, is every insert batch an actor
// saw acknowledged (RUN/acks-<actor>.csv: actor, shard, sequence, transitions) stored in its
// shard (RUN/replay-<s>/, recovered as a restarted shard recovers it), transition for
// transition? For the tests of runs spread over hosts (tests/slurm/), where the processes
// are killed by the test and the run continues elsewhere. Prints the counts; exits 0 when
// nothing acknowledged is missing, 1 naming the first missing batch, 2 for bad usage.
// Only for runs whose replay fits in memory and whose capacity was not overrun (a batch
// evicted by newer ones is not "lost").
#include <cstdio>
#include <filesystem>
#include <map>
#include <string>
#include <tuple>

#include "actor/envs/wrappers.h"
#include "common/config.h"
#include "replay/shard_server.h"
#include "replay/table.h"
#include "tests/support/files.h"

namespace fs = std::filesystem;
using Key = std::tuple<uint32_t, int, uint64_t>;  // actor, shard, batch sequence

int main(int argc, char** argv) {
  if (argc != 2) {
    std::fprintf(stderr, "usage: ledger_audit RUN_DIR\n");
    return 2;
  }
  const fs::path run(argv[1]);
  const polyak::RunConfig config = polyak::load_config((run / "config.toml").string());
  const polyak::EnvSpec env = polyak::run_env_spec(config);
  std::map<Key, uint32_t> acks, items;
  for (int a = 0; a < config.topology.actors; ++a) {
    const auto rows = polyak::test::read_csv(run / ("acks-" + std::to_string(a) + ".csv"));
    for (const auto& row : rows) {
      if (row.empty() || row[0] == "actor") continue;  // headers (a restarted actor's ledger continues the file)
      const Key key{uint32_t(std::stoul(row.at(0))), std::stoi(row.at(1)), std::stoull(row.at(2))};
      if (!acks.emplace(key, uint32_t(std::stoul(row.at(3)))).second) {
        std::printf("actor %u batch %llu on shard %d acknowledged twice\n", std::get<0>(key),
                    static_cast<unsigned long long>(std::get<2>(key)), std::get<1>(key));
        return 1;
      }
    }
  }
  if (acks.empty()) {
    std::printf("no acknowledgement in %s/acks-*.csv: was actor.ack_ledger on?\n", run.string().c_str());
    return 1;
  }
  uint64_t stored = 0;
  for (int s = 0; s < config.topology.shards; ++s) {
    polyak::replay::ShardOptions o;
    o.index = s;
    o.endpoint = "inproc://audit-" + std::to_string(s);
    o.capacity = config.shard_capacity();
    o.obs_dim = env.observation.size();
    o.action_dim = env.action.size();
    o.frames = polyak::replay::frame_layout(env.observation, o.capacity, config.shard_frame_capacity(), config.actor.send_batch,
                                            config.replay.n_step);
    o.selector = config.replay.selector;
    o.priority_exponent = config.replay.priority_exponent;
    o.data_dir = (run / ("replay-" + std::to_string(s))).string();
    o.sync = false;
    zmq::context_t context(0);
    polyak::replay::ShardServer server(context, o);
    const auto& table = server.table();
    for (int64_t slot = 0; slot < table.size(); ++slot) {
      const uint64_t origin = table.origin(slot);
      ++items[Key{polyak::replay::origin_actor(origin), s, polyak::replay::origin_sequence(origin)}];
      ++stored;
    }
  }
  uint64_t acknowledged = 0;
  for (const auto& [key, count] : acks) {
    acknowledged += count;
    const auto it = items.find(key);
    if (it == items.end() || it->second != count) {
      std::printf("LOST: actor %u batch %llu on shard %d: %u transitions acknowledged, %u stored\n", std::get<0>(key),
                  static_cast<unsigned long long>(std::get<2>(key)), std::get<1>(key), count,
                  it == items.end() ? 0u : it->second);
      return 1;
    }
  }
  std::printf("ledger audit: %zu batches (%llu transitions) acknowledged, all stored; %zu batches (%llu transitions) stored\n",
              acks.size(), static_cast<unsigned long long>(acknowledged), items.size(),
              static_cast<unsigned long long>(stored));
  return 0;
}
