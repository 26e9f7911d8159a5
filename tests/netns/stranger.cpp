// netns_stranger RUN_DIR SECONDS: a host on the run's network without the run's keys
// (tests/netns/netns_test.sh runs it in a namespace of its own). It knows what anyone on the
// wire could: the endpoints (RUN/rendezvous) and the servers' public key (RUN/keys/server.pub).
// For SECONDS it tries, again and again, to get anything from them:
//   - every shard, with CURVE and a key pair of its own (not on the allow-list): a hello, a
//     stats request and a sample request; and the same without any security;
//   - the learner's weights, subscribed to with CURVE and its own key, and without security.
// Prints what it sent and what came back; exits 0 when nothing came back, 1 when anything
// did, 2 on bad usage. Bounded: at most a few hundred connections, for SECONDS.
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <memory>
#include <string>
#include <thread>
#include <vector>
#include <zmq.hpp>

#include "common/security.h"
#include "deploy/node.h"
#include "tests/replay/request_frames.h"

namespace fs = std::filesystem;

int main(int argc, char** argv) {
  if (argc != 3) {
    std::fprintf(stderr, "usage: netns_stranger RUN_DIR SECONDS\n");
    return 2;
  }
  const fs::path run(argv[1]);
  const double seconds = std::atof(argv[2]);
  const polyak::RunConfig config = polyak::load_config((run / "config.toml").string());
  const auto rendezvous = polyak::deploy::read_rendezvous(run, config.topology.shards);
  if (!rendezvous) {
    std::fprintf(stderr, "netns_stranger: no rendezvous in %s\n", run.string().c_str());
    return 2;
  }
  const std::string server_public = polyak::bus::read_public_key((run / "keys" / "server.pub").string());
  zmq::context_t context(1);
  uint64_t sent = 0, connections = 0, received = 0;
  const auto until = std::chrono::steady_clock::now() + std::chrono::milliseconds(int64_t(seconds * 1000));
  while (std::chrono::steady_clock::now() < until) {
    for (const bool curve : {true, false}) {
      // A fresh key pair each round: a stranger may try as many identities as it likes.
      std::unique_ptr<polyak::bus::Security> security;
      if (curve) {
        security = std::make_unique<polyak::bus::Security>(context, std::nullopt, std::vector<std::string>{},
                                                           polyak::bus::generate_keypair(), server_public);
      }
      std::vector<zmq::socket_t> sockets;
      for (const auto& endpoint : rendezvous->endpoints.shards) {
        zmq::socket_t s(context, zmq::socket_type::dealer);
        s.set(zmq::sockopt::linger, 0);
        if (security) security->configure_client(s);
        s.connect(endpoint);
        zmq::message_t frames[] = {polyak::replay::hello_frame(0, 99), polyak::replay::stats_frame(),
                                   polyak::replay::sample_frame(1, 16)};
        for (auto& frame : frames) {
          if (s.send(frame, zmq::send_flags::dontwait)) ++sent;
        }
        sockets.push_back(std::move(s));
        ++connections;
      }
      zmq::socket_t sub(context, zmq::socket_type::sub);
      sub.set(zmq::sockopt::linger, 0);
      if (security) security->configure_client(sub);
      sub.set(zmq::sockopt::subscribe, "");
      sub.connect(rendezvous->endpoints.weights);
      ++connections;
      // Listen for a second on everything.
      const auto listen_until = std::chrono::steady_clock::now() + std::chrono::seconds(1);
      while (std::chrono::steady_clock::now() < listen_until) {
        zmq::message_t weights;
        if (sub.recv(weights, zmq::recv_flags::dontwait)) ++received;
        for (auto& s : sockets) {
          zmq::message_t m;
          if (s.recv(m, zmq::recv_flags::dontwait)) ++received;
        }
        std::this_thread::sleep_for(std::chrono::milliseconds(10));
      }
    }
  }
  std::printf("stranger: %llu connections, %llu messages sent, %llu received\n", static_cast<unsigned long long>(connections),
              static_cast<unsigned long long>(sent), static_cast<unsigned long long>(received));
  return received == 0 ? 0 : 1;
}
