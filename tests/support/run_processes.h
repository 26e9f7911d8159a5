// The live processes of one `polyak train` run, found in /proc: those whose executable is
// one of this build's role binaries (polyak-learner, polyak-actor, polyak-replay) and whose
// command line mentions the run (its directory, which every role's --config names).
#pragma once

#include <sys/types.h>

#include <algorithm>
#include <filesystem>
#include <string>
#include <system_error>
#include <vector>

#include "tests/support/files.h"

namespace polyak::test {

struct RunProcess {
  pid_t pid = -1;
  std::string program;            // "polyak-learner"
  std::vector<std::string> argv;  // its command line

  // The value after `flag` on its command line ("" if none).
  std::string flag(const std::string& name) const {
    const auto it = std::find(argv.begin(), argv.end(), name);
    return it == argv.end() || it + 1 == argv.end() ? "" : *(it + 1);
  }
  // Cpus_allowed_list of each of its threads ("0-1", "1").
  std::vector<std::string> thread_cpus() const {
    std::vector<std::string> lists;
    std::error_code ec;
    for (const auto& task : std::filesystem::directory_iterator("/proc/" + std::to_string(pid) + "/task", ec)) {
      const std::string status = slurp(task.path() / "status");
      const auto at = status.find("Cpus_allowed_list:\t");
      if (at == std::string::npos) continue;
      const auto begin = at + 19;
      lists.push_back(status.substr(begin, status.find('\n', begin) - begin));
    }
    return lists;
  }
};

// Processes running (not zombies) from POLYAK_BIN_DIR's role binaries whose command line
// contains `needle`.
inline std::vector<RunProcess> run_processes(const std::string& needle) {
  namespace fs = std::filesystem;
  std::vector<RunProcess> found;
  const fs::path bin = fs::weakly_canonical(POLYAK_BIN_DIR);
  std::error_code ec;
  for (const auto& entry : fs::directory_iterator("/proc", ec)) {
    const std::string name = entry.path().filename();
    if (name.find_first_not_of("0123456789") != std::string::npos) continue;
    std::error_code link_error;
    const fs::path exe = fs::read_symlink(entry.path() / "exe", link_error);  // fails for zombies
    if (link_error || exe.parent_path() != bin || exe.filename().string().rfind("polyak-", 0) != 0) continue;
    const std::string stat = slurp(entry.path() / "stat");
    const auto paren = stat.rfind(')');
    if (paren == std::string::npos || paren + 2 >= stat.size() || stat[paren + 2] == 'Z') continue;
    const std::string cmdline = slurp(entry.path() / "cmdline");
    if (cmdline.find(needle) == std::string::npos) continue;
    RunProcess p;
    p.pid = pid_t(std::stoi(name));
    p.program = exe.filename().string();
    for (size_t begin = 0; begin < cmdline.size();) {
      const size_t end = cmdline.find('\0', begin);
      p.argv.push_back(cmdline.substr(begin, end - begin));
      if (end == std::string::npos) break;
      begin = end + 1;
    }
    found.push_back(std::move(p));
  }
  return found;
}

}  // namespace polyak::test
