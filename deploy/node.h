// `polyak node`: one host's share of a run whose processes are spread over several hosts —
// the steps of a Slurm job (deploy/slurm/slurm.h), or hosts a user starts by hand. The run
// directory (runs/NAME, laid out beforehand: config.toml with its keys) is on a file system
// every host sees, and is the same layout as a local run's.
//
// Serving host (`polyak node RUN --serve`): the replay shards and the learner, bound on this
// host's address (--host, else the first non-loopback address this host's name resolves to)
// at free ports, or at the ports of RUN/rendezvous when it names this host and they are free
// (a restart in the same place keeps them). It then writes RUN/rendezvous — the job token and
// the endpoints — atomically, holds the run lock, and supervises its roles as `polyak train`
// does: restarts within the config's limits, the learner's checkpoint on SIGINT or SIGTERM,
// the same exit status (0 finished, 1 a role failed, 130 stopped). It resumes the run when
// the directory holds a checkpoint.
//
// Actor host (`polyak node RUN --actors 0,1`, or in a Slurm step the share of actor ids
// i with i mod SLURM_NTASKS = SLURM_PROCID): waits (up to --wait seconds) for a rendezvous
// with its job token, starts its actors against those endpoints, restarts one that dies, and
// restarts them all when the rendezvous changes (the serving host restarted, perhaps
// elsewhere). It exits 0 once every actor got the learner's Shutdown, 130 on SIGINT/SIGTERM,
// 1 when an actor failed for good or no rendezvous came.
#pragma once

#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include "deploy/progress.h"
#include "deploy/run_layout.h"

namespace polyak::deploy {

struct NodeOptions {
  std::string run_dir;
  bool serve = false;            // else: actors
  std::vector<int> actors;       // the actor ids of this host (empty: from SLURM_PROCID/SLURM_NTASKS)
  std::string host;              // --serve: the address to bind ("": this host's)
  std::string job;               // the token that ties hosts to one start of the run (a Slurm job id)
  double wait_s = 600;           // actors: how long to wait for the serving host's rendezvous
  std::string command_line;      // appended to the run's command.txt
  ProgressMode progress = ProgressMode::kAuto;
};

int run_node(const NodeOptions& options);

// RUN/rendezvous: where the serving host listens, for one job token.
struct Rendezvous {
  std::string job;
  Endpoints endpoints;
};
std::filesystem::path rendezvous_path(const std::filesystem::path& run_dir);
// Atomic (write to a temporary, rename): a reader sees the old file or the new one.
void write_rendezvous(const std::filesystem::path& run_dir, const Rendezvous& rendezvous);
// nullopt when there is none; throws ConfigError naming the file and what is wrong when it is
// malformed or does not give `shards` tcp:// shard endpoints.
std::optional<Rendezvous> read_rendezvous(const std::filesystem::path& run_dir, int shards);

// The address other hosts reach this one at: the first non-loopback IPv4 address its name
// resolves to, else 127.0.0.1.
std::string this_host_address();

// "0,2-3" -> {0, 2, 3}; every id in [0, count). Throws ConfigError naming the option.
std::vector<int> parse_actor_ids(const std::string& text, int count);

}  // namespace polyak::deploy
