// Runs a command through the shell for the tests that drive the `polyak` binaries,
// capturing what it prints.
#pragma once

#include <cstdio>
#include <string>
#include <sys/wait.h>

namespace polyak::test {

struct CommandOutput {
  int status = -1;   // the exit code; -1 if the command did not exit normally
  std::string text;  // stdout and stderr, interleaved
};

inline CommandOutput run_command(const std::string& command) {
  CommandOutput out;
  FILE* p = popen((command + " 2>&1").c_str(), "r");
  if (!p) return out;
  char buf[4096];
  while (size_t n = fread(buf, 1, sizeof buf, p)) out.text.append(buf, n);
  const int status = pclose(p);
  out.status = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  return out;
}

}  // namespace polyak::test
