// A hostile local client for the soak (tests/soak/soak.sh --hostile): floods one replay
// shard until killed, at a bounded rate, as the two neighbours of issue 16 would.
//
//   hostile_client ENDPOINT SECRET_FILE [MESSAGES_PER_S [STRANGER_SOCKETS]]
//
// - A stranger (another user, who cannot read the run's 0600 secret): 16 DEALERs (or
//   STRANGER_SOCKETS; 0: no stranger) with a
//   wrong secret, each closed and opened again every 100 ms, each sending a hello that
//   would take actor 0's stream, a sample request and a poisoned insert. Every handshake
//   is refused by the shard's ZAP handler; nothing it sends reaches the shard.
// - A buggy participant (a script of the run's own user, holding the secret): one DEALER
//   sending, round-robin, garbage bytes, hellos and inserts for actor ids the run does not
//   have, inserts with a reward of 3e38, priority updates (NaN, 1e300) for keys
//   the shard never issued, and stats requests, MESSAGES_PER_S of them a second (default
//   2000; 0: no participant). It sends no well-formed sample request (a participant's samples are charged to
//   the rate limiter like the learner's: README, "Hostile neighbours") and no hello for an
//   actor of the run (a participant may restart any actor: that is what the secret means).
// Prints once a second what it sent. Exits 2 on bad arguments.
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <limits>
#include <memory>
#include <string>
#include <thread>
#include <vector>
#include <zmq.hpp>

#include "common/bus.h"
#include "common/security.h"
#include "tests/replay/request_frames.h"

namespace polyak {
namespace {

using Clock = std::chrono::steady_clock;

struct Sent {
  std::atomic<uint64_t> participant = 0, stranger = 0, stranger_sockets = 0;
};

// One of the participant's hostile messages, the i-th of the round.
zmq::message_t participant_frame(uint64_t i, uint32_t obs_dim) {
  switch (i % 6) {
    case 0: {
      std::string garbage(48, '\0');
      for (size_t b = 0; b < garbage.size(); ++b) garbage[b] = char((i * 131 + b * 7) & 0xff);
      return zmq::message_t(garbage.data(), garbage.size());
    }
    case 1:
      return replay::hello_frame(uint32_t(1000 + i % 100000), i);  // an actor id the run does not have
    case 2:
      return replay::insert_frame(0, i, 1, obs_dim, 1, 3e38f);  // rejected at the door, before the stream
    case 3:
      return replay::insert_frame(uint32_t(1000 + i % 100000), 0, i, obs_dim, 1, 0.f);  // no such actor: refused
    case 4:
      return replay::priorities_frame({i, i + 1, i + 2}, {1.0, std::numeric_limits<double>::quiet_NaN(), 1e300});
    default:
      return replay::stats_frame();
  }
}

// Strangers: `sockets` DEALERs with a wrong secret, remade every 100 ms.
void run_strangers(zmq::context_t& context, const std::string& endpoint, int count, Sent& sent) {
  const bus::Security wrong(context, std::string(64, 'f'), bus::Role::kClient);
  for (;;) {
    std::vector<std::unique_ptr<zmq::socket_t>> sockets;
    for (int s = 0; s < count; ++s) {
      sockets.push_back(std::make_unique<zmq::socket_t>(context, zmq::socket_type::dealer));
      sockets.back()->set(zmq::sockopt::linger, 0);
      bus::connect(*sockets.back(), endpoint, &wrong);
      ++sent.stranger_sockets;
      for (int kind = 0; kind < 3; ++kind) {
        zmq::message_t f = kind == 0   ? replay::hello_frame(0, 0xbad)
                           : kind == 1 ? replay::sample_frame(sent.stranger.load(), 256)
                                       : replay::insert_frame(0, 0, 0xbad, 3, 1, 3e38f);
        if (sockets.back()->send(f, zmq::send_flags::dontwait)) ++sent.stranger;
      }
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
  }
}

int run(int argc, char** argv) {
  if (argc < 3 || argc > 5) {
    std::fprintf(stderr, "usage: hostile_client ENDPOINT SECRET_FILE [MESSAGES_PER_S [STRANGER_SOCKETS]]\n");
    return 2;
  }
  const std::string endpoint = argv[1];
  const double rate = argc >= 4 ? std::atof(argv[3]) : 2000;
  if (!(rate >= 0 && rate <= 1e6)) {
    std::fprintf(stderr, "hostile_client: MESSAGES_PER_S must be in [0, 1e6], got %s\n", argv[3]);
    return 2;
  }
  const int strangers = argc == 5 ? std::atoi(argv[4]) : 16;
  if (strangers < 0 || strangers > 1000) {
    std::fprintf(stderr, "hostile_client: STRANGER_SOCKETS must be in [0, 1000], got %s\n", argv[4]);
    return 2;
  }
  zmq::context_t context(1);
  const bus::Security participant(context, bus::read_run_secret(argv[2]), bus::Role::kClient);
  zmq::socket_t dealer(context, zmq::socket_type::dealer);
  dealer.set(zmq::sockopt::linger, 0);
  dealer.set(zmq::sockopt::rcvhwm, 100);  // replies it never reads are dropped here, not piled up
  bus::connect(dealer, endpoint, &participant);

  Sent sent;
  std::thread stranger_thread([&] { run_strangers(context, endpoint, strangers, sent); });
  const auto start = Clock::now();
  auto next_report = start + std::chrono::seconds(1);
  for (uint64_t i = 0;; ++i) {
    const double at_s = rate > 0 ? double(i) / rate : double(i) * 0.1;  // no participant: only report
    std::this_thread::sleep_until(start + std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(at_s)));
    zmq::message_t f = participant_frame(i, 3);
    if (rate > 0 && dealer.send(f, zmq::send_flags::dontwait)) ++sent.participant;
    for (zmq::message_t reply; dealer.recv(reply, zmq::recv_flags::dontwait);) {
    }
    if (Clock::now() >= next_report) {
      std::printf("hostile_client %s: %llu participant messages, %llu stranger messages on %llu sockets\n",
                  endpoint.c_str(), (unsigned long long)sent.participant.load(), (unsigned long long)sent.stranger.load(),
                  (unsigned long long)sent.stranger_sockets.load());
      std::fflush(stdout);
      next_report += std::chrono::seconds(1);
    }
  }
}

}  // namespace
}  // namespace polyak

int main(int argc, char** argv) { return polyak::run(argc, argv); }
