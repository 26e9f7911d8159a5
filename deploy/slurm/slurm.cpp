#include "deploy/slurm/slurm.h"

#include <sys/stat.h>
#include <unistd.h>

#include <chrono>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <thread>

#include "common/clock.h"
#include "common/config.h"
#include "common/security.h"
#include "common/signals.h"
#include "common/subprocess.h"
#include "deploy/run_layout.h"
#include "deploy/supervisor.h"

namespace polyak::deploy {
namespace fs = std::filesystem;
namespace {

fs::path job_script_path(const fs::path& run_dir) { return run_dir / "slurm" / "job.sh"; }

// A word a line of the script carries as it is: printable, no blank, no shell or sbatch
// pattern character. Throws ConfigError naming `what`.
void check_word(const std::string& word, const std::string& what, bool path) {
  for (const char c : word) {
    const bool bad = c <= ' ' || c == 127 || c == '%' || c == '"' || c == '\'' || c == '\\' || c == '$' || c == '`' ||
                     (!path && c == ';');
    if (bad) {
      throw ConfigError(what + " '" + clip_for_message(word) + "' has a character a job script line cannot carry (" +
                        (c <= ' ' ? std::string("a blank or control character") : std::string(1, c)) +
                        "); " + (path ? "choose a run directory without it" : "give sbatch options as --name=value"));
    }
  }
}

// CURVE key pairs of the run in `dir` (mode 0700): server (shards and learner bind with it),
// client (actors and learner connect with it), and allowed/ holding the client's public key.
void make_run_keys(const fs::path& dir, RunConfig& config) {
  fs::create_directories(dir / "allowed");
  fs::permissions(dir, fs::perms::owner_all, fs::perm_options::replace);
  fs::permissions(dir / "allowed", fs::perms::owner_all, fs::perm_options::replace);
  bus::write_keypair((dir / "server").string(), bus::generate_keypair());
  bus::write_keypair((dir / "client").string(), bus::generate_keypair());
  fs::copy_file(dir / "client.pub", dir / "allowed" / "client.pub");
  config.security.curve = true;
  config.security.server_key = (dir / "server.key").string();
  config.security.server_public_key = (dir / "server.pub").string();
  config.security.client_key = (dir / "client.key").string();
  config.security.allowed_clients = (dir / "allowed").string();
  config.security.secret_file.clear();
}

// A new run's directory with config.toml, its keys and slurm/job.sh; nothing is left of it
// when this throws. Returns the directory.
fs::path lay_out_slurm_run(const SlurmOptions& o) {
  TrainOptions t = o.train;
  t.overrides.push_back("network.transport=tcp");
  RunConfig config = load_train_config(t);
  if (config.run.name.empty()) config.run.name = run_directory(config).filename().string();
  const fs::path run_dir = fs::absolute(run_directory(config)).lexically_normal();
  config.run.runs_dir = run_dir.parent_path().string();
  check_word(run_dir.string(), "the run directory", true);
  if (fs::exists(run_dir / "config.toml")) {
    throw ConfigError("run directory " + run_dir.string() +
                      " already holds a run; continue it with `polyak slurm --resume " + run_dir.string() +
                      "`, or choose another run.name (--set run.name=NAME)");
  }
  if (o.actor_nodes > config.topology.actors) {
    throw ConfigError("--actor-nodes " + std::to_string(o.actor_nodes) + " is more than topology.actors (" +
                      std::to_string(config.topology.actors) + "): every actor node runs at least one actor; raise --actors");
  }
  SlurmJobOptions job;
  job.run_dir = run_dir.string();
  job.actor_nodes = o.actor_nodes;
  job.host = o.host;
  job.server_cpus = o.server_cpus > 0 ? o.server_cpus : std::max(2, config.topology.shards + 1);
  job.actor_cpus = o.actor_cpus > 0 ? o.actor_cpus : (config.topology.actors + o.actor_nodes - 1) / o.actor_nodes;
  const std::string script = slurm_job_script(run_dir.string(), executable_dir() + "/polyak",
                                              "polyak-" + config.run.name, job, o.sbatch_args);
  const bool made = fs::create_directories(run_dir);
  try {
    if (o.curve && !config.security.curve) make_run_keys(run_dir / "keys", config);
    if (config.security.curve) bus::Security::check_config(config, bus::Role::kBoth);
    LayoutOptions lo;
    lo.command_line = o.train.command_line;
    lo.code_version = o.train.code_version;
    lo.bin_dir = executable_dir();
    RunLayout layout(config, lo, CpuPlacement{});
    fs::create_directories(run_dir / "slurm");
    std::ofstream(job_script_path(run_dir)) << script;
    fs::permissions(job_script_path(run_dir), fs::perms::owner_all | fs::perms::group_read | fs::perms::group_exec,
                    fs::perm_options::replace);
  } catch (...) {
    std::error_code ignored;
    if (made) fs::remove_all(run_dir, ignored);
    throw;
  }
  return run_dir;
}

// sbatch [--wait] SCRIPT: prints the job id as soon as sbatch says it; returns sbatch's exit
// status (with --wait, the job's).
int submit(const fs::path& run_dir, bool wait) {
  const std::string sbatch = find_program("sbatch");
  if (sbatch.empty()) {
    std::cerr << "polyak slurm: sbatch is not on PATH (is this a Slurm login node?); the job script is "
              << job_script_path(run_dir).string() << "\n";
    return 1;
  }
  Subprocess::Options so;
  so.argv = {sbatch, "--parsable"};
  if (wait) so.argv.push_back("--wait");
  so.argv.push_back(job_script_path(run_dir).string());
  so.pipe_stdout = true;
  Subprocess process(std::move(so));
  std::string out;  // "JOBID[;CLUSTER]\n", as soon as the job is queued
  bool said = false;
  char buf[256];
  for (ssize_t n; (n = ::read(process.stdout_fd(), buf, sizeof buf)) != 0;) {
    if (n < 0 && errno == EINTR) continue;
    if (n < 0) break;
    out.append(buf, size_t(n));
    if (!said && out.find('\n') != std::string::npos) {
      said = true;
      const std::string id = out.substr(0, out.find_first_of(";\n"));
      std::cout << "polyak slurm: submitted job " << id << " for " << run_dir.string() << " (output: "
                << (run_dir / "logs" / ("slurm-" + id + ".out")).string() << ")" << (wait ? "; waiting for it to end" : "")
                << std::endl;
    }
  }
  const int status = process.wait().value_or(0);
  const int code = WIFEXITED(status) ? WEXITSTATUS(status) : 1;
  if (!said) {
    std::cerr << "polyak slurm: sbatch " << describe_exit(status) << "; nothing was submitted (its message is above); the job script is "
              << job_script_path(run_dir).string() << "\n";
    return 1;
  }
  if (wait) std::cout << "polyak slurm: the job ended with exit status " << code << std::endl;
  return code;
}

}  // namespace

std::string slurm_job_script(const std::string& run_dir, const std::string& polyak, const std::string& job_name,
                             const SlurmJobOptions& job, const std::vector<std::string>& sbatch_args) {
  check_word(run_dir, "the run directory", true);
  check_word(polyak, "the polyak executable's path", true);
  check_word(job_name, "the job name", true);
  for (const auto& a : sbatch_args) {
    check_word(a, "--sbatch-arg", false);
    if (a.size() < 2 || a[0] != '-') throw ConfigError("--sbatch-arg '" + clip_for_message(a) + "' is not an sbatch option (--name=value)");
  }
  std::string extra;
  for (const auto& a : sbatch_args) extra += "#SBATCH " + a + "\n";
  std::string s;
  s += "#!/bin/bash\n";
  s += "# Written by `polyak slurm` (deploy/slurm/slurm.h). A heterogeneous job: component 0 runs the\n";
  s += "# replay shards and the learner on one node, component 1 the actors on " + std::to_string(job.actor_nodes) +
       " node(s).\n";
  s += "# Continue the run after scancel or a time limit: polyak slurm --resume " + run_dir + "\n";
  s += "#SBATCH --job-name=" + job_name + "\n";
  s += "#SBATCH --output=" + run_dir + "/logs/slurm-%j.out\n";
  s += "#SBATCH --open-mode=append\n";
  s += "#SBATCH --nodes=1\n#SBATCH --ntasks=1\n#SBATCH --cpus-per-task=" + std::to_string(job.server_cpus) + "\n";
  s += extra;
  s += "#SBATCH hetjob\n";
  s += "#SBATCH --nodes=" + std::to_string(job.actor_nodes) + "\n#SBATCH --ntasks-per-node=1\n";
  s += "#SBATCH --cpus-per-task=" + std::to_string(job.actor_cpus) + "\n";
  s += extra;
  s += "exec " + polyak + " slurm-job " + run_dir + " --actor-nodes " + std::to_string(job.actor_nodes) + " --server-cpus " +
       std::to_string(job.server_cpus) + " --actor-cpus " + std::to_string(job.actor_cpus) +
       (job.host.empty() ? "" : " --host " + job.host) + "\n";
  return s;
}

int slurm_submit(const SlurmOptions& options) {
  fs::path run_dir;
  try {
    if (!options.train.resume_dir.empty()) {
      run_dir = fs::absolute(options.train.resume_dir).lexically_normal();
      if (!fs::exists(job_script_path(run_dir))) {
        throw ConfigError("--resume " + run_dir.string() + ": no " + job_script_path(run_dir).string() +
                          " there; `polyak slurm --resume` continues runs `polyak slurm` started (`polyak train --resume` "
                          "continues local ones)");
      }
      std::ofstream(run_dir / "command.txt", std::ios::app) << options.train.command_line << "\n";
    } else {
      run_dir = lay_out_slurm_run(options);
    }
  } catch (const ConfigError& e) {
    std::cerr << "polyak slurm: " << e.what() << "\n";
    return 2;
  }
  if (!options.submit) {
    std::cout << "polyak slurm: wrote " << job_script_path(run_dir).string() << "; submit it with: sbatch "
              << job_script_path(run_dir).string() << std::endl;
    return 0;
  }
  return submit(run_dir, options.wait);
}

int slurm_job(const SlurmJobOptions& o) {
  const auto& stop = install_stop_signals();
  const char* job = std::getenv("SLURM_JOB_ID");
  const std::string srun = find_program("srun");
  if (job == nullptr || srun.empty()) {
    std::cerr << "polyak slurm-job: runs inside a Slurm job (" << (job == nullptr ? "no SLURM_JOB_ID" : "no srun on PATH")
              << "); submit the run with `polyak slurm`\n";
    return 2;
  }
  const fs::path run_dir = fs::absolute(o.run_dir).lexically_normal();
  RunConfig config;
  try {
    config = load_config((run_dir / "config.toml").string());
  } catch (const ConfigError& e) {
    std::cerr << "polyak slurm-job: " << e.what() << "\n";
    return 2;
  }
  const std::string polyak = executable_dir() + "/polyak";
  const std::string log = (run_dir / "logs" / ("slurm-" + std::string(job) + ".out")).string();
  RoleCommand server{"serving step",
                     {srun, "--het-group=0", "--nodes=1", "--ntasks=1", "--cpus-per-task=" + std::to_string(o.server_cpus),
                      "--kill-on-bad-exit=1", polyak, "node", run_dir.string(), "--serve", "--job", job},
                     {}};
  if (!o.host.empty()) {
    server.argv.push_back("--host");
    server.argv.push_back(o.host);
  }
  RoleCommand actors{"actor step",
                     {srun, "--het-group=1", "--nodes=" + std::to_string(o.actor_nodes), "--ntasks=" + std::to_string(o.actor_nodes),
                      "--ntasks-per-node=1", "--cpus-per-task=" + std::to_string(o.actor_cpus),
                      "--kill-on-bad-exit=1",  // a task that dies ends the step, which is then started again whole
                      polyak, "node",
                      run_dir.string(), "--job", job},
                     {}};
  std::cout << "polyak slurm-job: job " << job << ", run " << run_dir.string() << std::endl;
  Supervisor supervisor([](const std::string& line) { std::cout << line << std::endl; });
  supervisor.start_learner({server, log, config.learner.restarts, ", resuming from the learner's checkpoint", {}, SIGTERM});
  supervisor.start({actors, log, config.actor.restarts, "", {}, SIGTERM});
  int code = 0;
  for (;;) {
    if (stop.load()) {
      std::cout << "polyak slurm-job: stopped (signal " << stop_signal() << "); the learner writes its checkpoint" << std::endl;
      supervisor.interrupt();
      code = 130;
      break;
    }
    const auto state = supervisor.check(now_seconds());
    if (state != Supervisor::State::kRunning) {
      code = state == Supervisor::State::kFinished ? 0 : 1;
      break;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
  }
  supervisor.shutdown(code == 0);
  if (!supervisor.failure().empty()) {
    std::cout << "polyak slurm-job: " << supervisor.failure() << std::endl;
    code = std::max(code, 1);
  }
  std::cout << "polyak slurm-job: the run " << (code == 0 ? "finished" : code == 130 ? "stopped; resumable" : "failed")
            << " (exit status " << code << ")" << std::endl;
  return code;
}

}  // namespace polyak::deploy
