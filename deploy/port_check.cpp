#include "deploy/port_check.h"

#include <netdb.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <system_error>

namespace polyak::deploy {
namespace fs = std::filesystem;
namespace {

// The inodes of the sockets bound to local port `port` in a /proc/net/tcp{,6} table (its
// columns: sl, local_address as HEX_IP:HEX_PORT, rem_address, st, ..., inode tenth).
std::vector<std::string> socket_inodes(const std::string& table, int port) {
  std::vector<std::string> inodes;
  std::ifstream in(table);
  std::string line;
  std::getline(in, line);  // header
  while (std::getline(in, line)) {
    std::istringstream fields(line);
    std::string slot, local, remote, state, queues, timer, retransmits, uid, timeout, inode;
    fields >> slot >> local >> remote >> state >> queues >> timer >> retransmits >> uid >> timeout >> inode;
    const auto colon = local.rfind(':');
    if (colon == std::string::npos || inode.empty() || inode == "0") continue;
    if (std::stoi(local.substr(colon + 1), nullptr, 16) == port) inodes.push_back(inode);
  }
  return inodes;
}

std::string process_name(const std::string& pid) {
  std::ifstream comm("/proc/" + pid + "/comm");
  std::string name;
  std::getline(comm, name);
  return name.empty() ? "?" : name;
}

// The pid whose file descriptors include socket `inode`; "" if none readable holds it, with
// `unreadable` set when some process's fds could not be read.
std::string owner_of(const std::string& inode, bool& unreadable) {
  const std::string target = "socket:[" + inode + "]";
  std::error_code ec;
  for (const auto& process : fs::directory_iterator("/proc", ec)) {
    const std::string pid = process.path().filename();
    if (pid.find_first_not_of("0123456789") != std::string::npos) continue;
    std::error_code fd_error;
    fs::directory_iterator fds(process.path() / "fd", fd_error);
    if (fd_error) {
      unreadable = unreadable || fd_error == std::errc::permission_denied;
      continue;
    }
    for (const auto& fd : fds) {
      std::error_code link_error;
      if (fs::read_symlink(fd.path(), link_error).string() == target) return pid;
    }
  }
  return "";
}

}  // namespace

std::string describe_port_holder(int port) {
  bool unreadable = false;
  for (const char* table : {"/proc/net/tcp", "/proc/net/tcp6"}) {
    for (const auto& inode : socket_inodes(table, port)) {
      const std::string pid = owner_of(inode, unreadable);
      if (!pid.empty()) return "pid " + pid + " (" + process_name(pid) + ")";
    }
  }
  return unreadable ? "a process whose /proc/PID/fd this user cannot read (another user's, or a protected one)"
                    : "no process this user can see (the socket may be closing)";
}

std::optional<std::string> first_busy_port(const std::string& host, const std::vector<int>& ports) {
  addrinfo hints{};
  hints.ai_family = AF_UNSPEC;
  hints.ai_socktype = SOCK_STREAM;
  hints.ai_flags = AI_NUMERICSERV;
  for (const int port : ports) {
    addrinfo* found = nullptr;
    const int rc = ::getaddrinfo(host.c_str(), std::to_string(port).c_str(), &hints, &found);
    if (rc != 0) return "network.host " + host + " does not resolve to an address to bind (" + gai_strerror(rc) + ")";
    std::string problem;
    const int fd = ::socket(found->ai_family, found->ai_socktype | SOCK_CLOEXEC, 0);
    if (fd < 0) {
      problem = std::string("cannot open a socket to test it: ") + std::strerror(errno);
    } else {
      const int on = 1;
      (void)::setsockopt(fd, SOL_SOCKET, SO_REUSEADDR, &on, sizeof on);
      if (::bind(fd, found->ai_addr, found->ai_addrlen) != 0) {
        const int error = errno;
        problem = error == EADDRINUSE ? "is in use by " + describe_port_holder(port)
                                      : std::string("cannot be bound: ") + std::strerror(error);
      }
    }
    if (fd >= 0) ::close(fd);
    ::freeaddrinfo(found);
    if (!problem.empty()) return "port " + std::to_string(port) + " on " + host + " " + problem;
  }
  return std::nullopt;
}

}  // namespace polyak::deploy
