// CPU placement. The learner owns one core; actors and shards share the others.
//
// Everything happens inside the process's allowed CPU set (sched_getaffinity: what taskset
// and cgroup cpusets leave it), or a subset of it named with `polyak train --cpus`. The
// learner's core is the lowest CPU of that set that no other Polyak learner on this machine
// holds: a learner's core is marked by an exclusive flock on LOCK_DIR/polyak-cpu-<N>.lock,
// held by the launcher and inherited by its learner process, so the kernel releases it when
// both are gone, however they die (no stale locks). LOCK_DIR is $POLYAK_CPU_LOCK_DIR, else
// /run/lock (tmpfs, emptied at boot), else /tmp. When every CPU of the set is held, the
// learner shares the lowest one; with a single allowed CPU nothing is pinned exclusively.
// Placement never fails and never pins anything outside the set.
#pragma once

#include <optional>
#include <string>
#include <vector>

namespace polyak {

// Pins the calling thread to `cpus`, leaving out any CPU outside the thread's current
// affinity (a pin never widens the allowed set). Threads it creates later inherit it;
// threads that already exist keep theirs. Returns false (and changes nothing) if no CPU is
// left or the kernel refuses.
bool pin_to_cpus(const std::vector<int>& cpus);
int cpu_count();

// The CPUs the calling thread may run on, ascending (all online CPUs if the kernel says nothing).
std::vector<int> allowed_cpus();
// "2,3", "0-3", "0,2-3" -> ascending CPUs without repeats. std::invalid_argument (naming the
// bad part) for anything else, an empty list included.
std::vector<int> parse_cpu_list(const std::string& text);
// Ascending CPUs -> "0-2,5" (the kernel's cpu list format).
std::string format_cpu_list(const std::vector<int>& cpus);
// The CPUs of `text` (parse_cpu_list) after checking that each is in `allowed`; throws
// std::invalid_argument naming the CPU and the allowed set otherwise.
std::vector<int> restrict_cpus(const std::string& text, const std::vector<int>& allowed);

// An exclusive flock on DIR/polyak-cpu-<N>.lock (a Polyak learner runs on CPU N). The file
// is opened close-on-exec: pass fd() to the one child that should share the lock. Movable,
// not copyable; the destructor closes this process's descriptor.
class CpuLock {
 public:
  // Never blocks: nothing when another holder has it or the file cannot be opened.
  static std::optional<CpuLock> try_lock(int cpu, const std::string& dir);
  ~CpuLock();
  CpuLock(CpuLock&& other) noexcept;
  CpuLock& operator=(CpuLock&& other) noexcept;
  CpuLock(const CpuLock&) = delete;
  CpuLock& operator=(const CpuLock&) = delete;

  int cpu() const { return cpu_; }
  int fd() const { return fd_; }

 private:
  CpuLock(int cpu, int fd) : cpu_(cpu), fd_(fd) {}
  int cpu_ = -1;
  int fd_ = -1;
};

// $POLYAK_CPU_LOCK_DIR, else /run/lock when writable, else /tmp.
std::string default_cpu_lock_dir();

struct CpuPlacement {
  std::vector<int> allowed;             // everything runs inside these
  int learner = -1;                     // the learner's core; -1: not pinned (one CPU)
  std::vector<int> others;              // actors and shards
  std::optional<CpuLock> learner_lock;  // the mark on the learner's core, unless shared
};

// The learner's core: the lowest CPU of `allowed` whose lock it gets (the lowest one,
// shared, when all are held; none with one CPU). Actors and shards get the rest of the set,
// or all of it with `share_learner_cpu` or a single CPU.
CpuPlacement place_cpus(const std::vector<int>& allowed, bool share_learner_cpu, const std::string& lock_dir);

}  // namespace polyak
