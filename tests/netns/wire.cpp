// netns_wire: a network between network namespaces, with latency and loss, for
// tests/netns/netns_test.sh. The kernels this project's tests run on may lack sch_netem (and
// sch_fq, for delay by timestamps): `tc qdisc add ... netem` says "Specified qdisc kind is
// unknown" there. So the link is emulated in user space: one TAP device per "host" (the test
// moves each into its namespace and gives it an address), joined by this process as a
// learning switch that holds every Ethernet frame for DELAY ± JITTER ms (uniform) and drops
// it with probability LOSS, as netem's delay/loss would (frames keep their order on each
// output, as netem's do with a rate). The kernels on both ends see real interfaces: their
// TCP stacks, retransmissions and congestion control do the rest.
//
//   netns_wire --delay-ms D --jitter-ms J --loss P --seed S --max-s T --stats FILE TAP...
//
// Prints "ready" once every TAP exists; exits after T seconds (bounded in time: a test that
// dies leaves nothing running for long) or on SIGTERM/SIGINT, writing per-TAP counters
// (frames in, out, dropped) to FILE. Exits 2 on bad arguments, 1 when a TAP cannot be made.
#include <fcntl.h>
#include <linux/if.h>
#include <linux/if_tun.h>
#include <poll.h>
#include <signal.h>
#include <sys/ioctl.h>
#include <unistd.h>

#include <array>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <deque>
#include <map>
#include <random>
#include <string>
#include <vector>

namespace {

using Clock = std::chrono::steady_clock;
volatile sig_atomic_t g_stop = 0;

struct Frame {
  Clock::time_point release;
  std::vector<unsigned char> bytes;
};

struct Tap {
  std::string name;
  int fd = -1;
  std::deque<Frame> queue;  // frames for this TAP, in release order
  uint64_t in = 0, out = 0, dropped = 0;
};

int open_tap(const std::string& name) {
  const int fd = ::open("/dev/net/tun", O_RDWR | O_NONBLOCK | O_CLOEXEC);
  if (fd < 0) return -1;
  ifreq ifr{};
  ifr.ifr_flags = IFF_TAP | IFF_NO_PI;
  std::strncpy(ifr.ifr_name, name.c_str(), IFNAMSIZ - 1);
  if (::ioctl(fd, TUNSETIFF, &ifr) < 0) {
    ::close(fd);
    return -1;
  }
  return fd;
}

using Mac = std::array<unsigned char, 6>;

}  // namespace

int main(int argc, char** argv) {
  double delay_ms = 10, jitter_ms = 2, loss = 0.005, max_s = 600;
  uint64_t seed = 1;
  std::string stats = "/dev/null";
  std::vector<Tap> taps;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    const bool has_value = i + 1 < argc;
    if (a == "--delay-ms" && has_value) delay_ms = std::atof(argv[++i]);
    else if (a == "--jitter-ms" && has_value) jitter_ms = std::atof(argv[++i]);
    else if (a == "--loss" && has_value) loss = std::atof(argv[++i]);
    else if (a == "--seed" && has_value) seed = std::strtoull(argv[++i], nullptr, 10);
    else if (a == "--max-s" && has_value) max_s = std::atof(argv[++i]);
    else if (a == "--stats" && has_value) stats = argv[++i];
    else if (!a.empty() && a[0] != '-' && a.size() < IFNAMSIZ) taps.push_back({a});
    else {
      std::fprintf(stderr, "netns_wire: bad argument '%s'\n", a.c_str());
      return 2;
    }
  }
  if (taps.size() < 2 || delay_ms < 0 || jitter_ms < 0 || jitter_ms > delay_ms || loss < 0 || loss >= 1 || max_s <= 0) {
    std::fprintf(stderr, "usage: netns_wire --delay-ms D --jitter-ms J<=D --loss 0<=P<1 --seed S --max-s T --stats FILE TAP TAP...\n");
    return 2;
  }
  for (auto& t : taps) {
    t.fd = open_tap(t.name);
    if (t.fd < 0) {
      std::fprintf(stderr, "netns_wire: cannot make TAP %s: %s\n", t.name.c_str(), std::strerror(errno));
      return 1;
    }
  }
  signal(SIGTERM, [](int) { g_stop = 1; });
  signal(SIGINT, [](int) { g_stop = 1; });
  std::printf("ready\n");
  std::fflush(stdout);

  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> jitter(-jitter_ms, jitter_ms), unit(0, 1);
  std::map<Mac, size_t> where;  // source MAC -> the TAP it came from
  const auto end = Clock::now() + std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(max_s));
  std::vector<pollfd> fds(taps.size());
  unsigned char buf[65536];
  while (!g_stop && Clock::now() < end) {
    // Sleep until a frame is due or one arrives (at most 1 ms: the release times are ms).
    for (size_t i = 0; i < taps.size(); ++i) fds[i] = {taps[i].fd, POLLIN, 0};
    ::poll(fds.data(), fds.size(), 1);
    const auto now = Clock::now();
    for (size_t i = 0; i < taps.size(); ++i) {
      for (;;) {
        const ssize_t n = ::read(taps[i].fd, buf, sizeof buf);
        if (n <= 0) break;
        ++taps[i].in;
        if (n < 14) continue;
        Mac dst, src;
        std::memcpy(dst.data(), buf, 6);
        std::memcpy(src.data(), buf + 6, 6);
        where[src] = i;
        const auto known = where.find(dst);
        const bool flood = (dst[0] & 1) != 0 || known == where.end();
        for (size_t j = 0; j < taps.size(); ++j) {
          if (j == i || (!flood && known->second != j)) continue;
          if (unit(rng) < loss) {
            ++taps[j].dropped;
            continue;
          }
          auto release = now + std::chrono::duration_cast<Clock::duration>(
                                   std::chrono::duration<double, std::milli>(delay_ms + jitter(rng)));
          if (!taps[j].queue.empty() && release < taps[j].queue.back().release) release = taps[j].queue.back().release;
          taps[j].queue.push_back({release, std::vector<unsigned char>(buf, buf + n)});
        }
      }
    }
    for (auto& t : taps) {
      while (!t.queue.empty() && t.queue.front().release <= now) {
        if (::write(t.fd, t.queue.front().bytes.data(), t.queue.front().bytes.size()) > 0) ++t.out;
        t.queue.pop_front();
      }
    }
  }
  if (FILE* f = std::fopen(stats.c_str(), "w")) {
    std::fprintf(f, "tap,frames_in,frames_out,dropped\n");
    for (const auto& t : taps) {
      std::fprintf(f, "%s,%llu,%llu,%llu\n", t.name.c_str(), static_cast<unsigned long long>(t.in),
                   static_cast<unsigned long long>(t.out), static_cast<unsigned long long>(t.dropped));
    }
    std::fclose(f);
  }
  for (auto& t : taps) ::close(t.fd);
  return 0;
}
