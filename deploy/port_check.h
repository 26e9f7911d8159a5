// Before a run starts: the TCP ports it will bind must be free, or it refuses to start.
//
// Two runs with one network.base_port would otherwise collide: the second run's servers fail
// with "Address already in use" while its actors connect to the first run's servers (which
// refuse them without the first run's secret, but the second run would limp on until its
// shards ran out of restarts). Checked by binding each port once and releasing it at once,
// with SO_REUSEADDR on as ZeroMQ binds: then a port only a listener holds is busy, while the
// TIME_WAIT connections a finished run leaves for a minute are not (with it off, a
// `--resume` right after a run would be refused for nothing).
#pragma once

#include <optional>
#include <string>
#include <vector>

namespace polyak::deploy {

// Who holds TCP port `port` on this host: "pid 1234 (polyak-replay)", or why that cannot be
// told (the socket is no longer listed, or belongs to a process whose /proc/PID/fd this
// user cannot read). Reads /proc/net/tcp, /proc/net/tcp6 and /proc/*/fd.
std::string describe_port_holder(int port);

// The first of `ports` on `host` that cannot be bound, with the reason and its holder:
// "port 5600 on 127.0.0.1 is in use (Address already in use) by pid 1234 (polyak-replay)".
// nullopt when all are free. `host` is an IPv4 or IPv6 address or a name getaddrinfo resolves;
// a host that does not resolve is reported as such.
std::optional<std::string> first_busy_port(const std::string& host, const std::vector<int>& ports);

}  // namespace polyak::deploy
