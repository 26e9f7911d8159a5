#include "common/affinity.h"

#include <fcntl.h>
#include <sched.h>
#include <sys/file.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstdlib>
#include <stdexcept>
#include <utility>

namespace polyak {

bool pin_to_cpus(const std::vector<int>& cpus) {
  cpu_set_t current;
  if (sched_getaffinity(0, sizeof current, &current) != 0) return false;
  cpu_set_t set;
  CPU_ZERO(&set);
  for (int c : cpus) {
    if (c >= 0 && c < CPU_SETSIZE && CPU_ISSET(c, &current)) CPU_SET(c, &set);
  }
  if (CPU_COUNT(&set) == 0) return false;
  return sched_setaffinity(0, sizeof(set), &set) == 0;
}

int cpu_count() {
  const long n = sysconf(_SC_NPROCESSORS_ONLN);
  return n > 0 ? int(n) : 1;
}

std::vector<int> allowed_cpus() {
  std::vector<int> cpus;
  cpu_set_t set;
  if (sched_getaffinity(0, sizeof set, &set) == 0) {
    for (int c = 0; c < CPU_SETSIZE; ++c) {
      if (CPU_ISSET(c, &set)) cpus.push_back(c);
    }
  }
  if (cpus.empty()) {
    for (int c = 0; c < cpu_count(); ++c) cpus.push_back(c);
  }
  return cpus;
}

std::vector<int> parse_cpu_list(const std::string& text) {
  const auto bad = [&](const std::string& part) {
    return std::invalid_argument("'" + part + "' in CPU list '" + text + "' is not a CPU or a range such as 0-3");
  };
  const auto number = [&](const std::string& digits, const std::string& part) {
    if (digits.empty() || digits.size() > 4 || digits.find_first_not_of("0123456789") != std::string::npos) throw bad(part);
    const int cpu = std::stoi(digits);
    if (cpu >= CPU_SETSIZE) throw bad(part);
    return cpu;
  };
  std::vector<int> cpus;
  size_t begin = 0;
  while (begin <= text.size()) {
    size_t end = text.find(',', begin);
    if (end == std::string::npos) end = text.size();
    const std::string part = text.substr(begin, end - begin);
    const size_t dash = part.find('-');
    const int first = number(part.substr(0, dash), part);
    const int last = dash == std::string::npos ? first : number(part.substr(dash + 1), part);
    if (last < first) throw bad(part);
    for (int c = first; c <= last; ++c) cpus.push_back(c);
    begin = end + 1;
  }
  std::sort(cpus.begin(), cpus.end());
  cpus.erase(std::unique(cpus.begin(), cpus.end()), cpus.end());
  return cpus;
}

std::string format_cpu_list(const std::vector<int>& cpus) {
  std::string out;
  for (size_t i = 0; i < cpus.size();) {
    size_t j = i;
    while (j + 1 < cpus.size() && cpus[j + 1] == cpus[j] + 1) ++j;
    out += (out.empty() ? "" : ",") + std::to_string(cpus[i]) + (j > i ? "-" + std::to_string(cpus[j]) : "");
    i = j + 1;
  }
  return out;
}

std::vector<int> restrict_cpus(const std::string& text, const std::vector<int>& allowed) {
  const auto cpus = parse_cpu_list(text);
  for (int c : cpus) {
    if (!std::binary_search(allowed.begin(), allowed.end(), c)) {
      throw std::invalid_argument("CPU " + std::to_string(c) + " is not one this process may run on (" +
                                  format_cpu_list(allowed) + ")");
    }
  }
  return cpus;
}

std::optional<CpuLock> CpuLock::try_lock(int cpu, const std::string& dir) {
  const std::string path = dir + "/polyak-cpu-" + std::to_string(cpu) + ".lock";
  // Read-only is enough for flock, and lets any user lock a file another user created;
  // O_CREAT only when it is missing (protected_regular refuses O_CREAT on others' files in /tmp).
  int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0 && errno == ENOENT) {
    fd = ::open(path.c_str(), O_RDONLY | O_CREAT | O_EXCL | O_CLOEXEC, 0644);
    if (fd >= 0) ::fchmod(fd, 0644);  // whatever the umask: others must be able to open it
    if (fd < 0 && errno == EEXIST) fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  }
  if (fd < 0) return std::nullopt;
  if (::flock(fd, LOCK_EX | LOCK_NB) != 0) {
    ::close(fd);
    return std::nullopt;
  }
  return CpuLock(cpu, fd);
}

CpuLock::~CpuLock() {
  if (fd_ >= 0) ::close(fd_);
}

CpuLock::CpuLock(CpuLock&& other) noexcept : cpu_(std::exchange(other.cpu_, -1)), fd_(std::exchange(other.fd_, -1)) {}

CpuLock& CpuLock::operator=(CpuLock&& other) noexcept {
  if (this != &other) {
    if (fd_ >= 0) ::close(fd_);
    cpu_ = std::exchange(other.cpu_, -1);
    fd_ = std::exchange(other.fd_, -1);
  }
  return *this;
}

std::string default_cpu_lock_dir() {
  if (const char* dir = std::getenv("POLYAK_CPU_LOCK_DIR"); dir != nullptr && *dir != '\0') return dir;
  if (::access("/run/lock", W_OK | X_OK) == 0) return "/run/lock";
  return "/tmp";
}

CpuPlacement place_cpus(const std::vector<int>& allowed, bool share_learner_cpu, const std::string& lock_dir) {
  CpuPlacement p;
  p.allowed = allowed;
  if (allowed.size() < 2) {  // one CPU: everything shares it, nothing is pinned exclusively
    p.others = allowed;
    return p;
  }
  for (int c : allowed) {
    if ((p.learner_lock = CpuLock::try_lock(c, lock_dir))) break;
  }
  p.learner = p.learner_lock ? p.learner_lock->cpu() : allowed.front();
  for (int c : allowed) {
    if (share_learner_cpu || c != p.learner) p.others.push_back(c);
  }
  return p;
}

}  // namespace polyak
