// CPU pinning. The learner owns one core; actors and shards share the others.
#pragma once

#include <vector>

namespace polyak {

// Pins the calling thread to `cpus` (threads it creates later inherit it; threads that
// already exist keep theirs).
// Returns false (and changes nothing) if the set is empty or the kernel refuses.
bool pin_to_cpus(const std::vector<int>& cpus);
int cpu_count();

}  // namespace polyak
