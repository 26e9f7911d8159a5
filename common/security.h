// CURVE encryption and client authentication for the bus (ZeroMQ's CurveZMQ + ZAP).
//
// The rule is one line: the side that binds is the CURVE server, the side that connects is
// the client (bus::bind / bus::connect apply it). A server lets a client in only if the
// client's public key is on the allow-list: CURVE alone authenticates no client, so every
// process with a server socket runs a ZAP handler (ZeroMQ RFC 27) that checks each
// handshake's key. libzmq in Debian 12 cannot be told to refuse clients when no ZAP handler
// is bound (ZMQ_ZAP_ENFORCE_DOMAIN is a draft option), so a Security that serves binds its
// handler before it configures any server socket: there is no window without one.
//
// Refusals are logged and counted: unknown keys (seen by the ZAP handler) and clients that
// do not speak CURVE at all or fail its handshake (seen by a socket monitor on every server
// socket).
//
// Without CURVE, a run launched by `polyak train` still proves who belongs to it: the launcher
// writes a random run secret (run_dir/secret, mode 0600) and every role connects with
// ZeroMQ's PLAIN mechanism, the secret as its password, which the same ZAP handler compares
// in constant time. A local process without the secret cannot send a shard, the learner's
// episode socket or the weights publisher anything, so it can neither take an actor's
// stream over nor read a welcome. PLAIN is not encryption: on other hosts, use CURVE.
// Why PLAIN and not "ipc only": ipc sockets in a 0700 directory keep other users out but
// not this user's other processes (a second run, a stray script), and tcp is needed across
// hosts; a secret covers both transports with one check.
//
// Key files (written by `polyak keygen PATH`): PATH.key holds the pair and must be readable
// by its owner only; PATH.pub holds the public key. An allow-list is a directory of .pub
// files that only its owner can write.
#pragma once

#include <atomic>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <thread>
#include <vector>
#include <zmq.hpp>

#include "common/config.h"
#include "common/log_limiter.h"

namespace polyak::bus {

struct KeyPair {
  std::string public_key;  // Z85, 40 characters
  std::string secret_key;
};

KeyPair generate_keypair();
// Writes PATH.key (mode 0600) and PATH.pub (0644); refuses to overwrite either.
void write_keypair(const std::string& path, const KeyPair& keys);
// Reads a .key file; throws std::runtime_error naming the file when it is readable by
// anyone but its owner, malformed, or its keys do not belong together.
KeyPair read_keypair(const std::string& path);
// Reads the public key of a .pub or .key file.
std::string read_public_key(const std::string& path);
// The public keys of every *.pub file in `dir` (which must not be writable by group or
// others); throws naming the file at fault.
std::vector<std::string> read_allow_list(const std::string& dir);

// A run secret: 32 random bytes (getrandom) as 64 hex characters.
std::string generate_run_secret();
// Creates `path` (O_CREAT | O_EXCL | O_NOFOLLOW, mode 0600) holding a new secret; throws
// std::runtime_error naming the file and errno when it exists or cannot be written.
void write_run_secret(const std::string& path);
// Reads a secret written by write_run_secret; throws std::runtime_error naming the file when
// it is a symlink, belongs to another user, is readable by group or others, or does not
// hold 64 hex characters.
std::string read_run_secret(const std::string& path);

// Which sockets a process opens: servers bind, clients connect.
enum class Role { kServer, kClient, kBoth };

class Security {
 public:
  // No CURVE: plain sockets.
  Security() = default;
  // CURVE with these keys. `server` (with `allowed`) is needed to bind, `client` (with
  // `server_public_key`) to connect. Serving binds the ZAP handler in `context` at once.
  Security(zmq::context_t& context, std::optional<KeyPair> server, std::vector<std::string> allowed,
           std::optional<KeyPair> client, std::string server_public_key);
  // PLAIN with the run's secret (no encryption): serving (kServer, kBoth) binds the ZAP
  // handler in `context` at once, which lets in only clients whose password is the secret.
  Security(zmq::context_t& context, std::string run_secret, Role role);
  // Must outlive every socket it configured: its ZAP handler goes with it, and a CURVE
  // server socket without a handler lets any client in.
  ~Security();
  Security(const Security&) = delete;
  Security& operator=(const Security&) = delete;

  // From the [security] section: CURVE if security.curve; else PLAIN with the run secret
  // if security.secret_file is set; else no security at all. Reads the files `role` needs,
  // throwing ConfigError naming the key and the file at fault.
  static std::unique_ptr<Security> from_config(zmq::context_t& context, const RunConfig& config, Role role);
  // Checks, without opening sockets, that every file `role` needs is there and sound.
  static void check_config(const RunConfig& config, Role role);

  bool enabled() const { return mechanism_ != Mechanism::kNone; }
  // Socket options for a socket about to bind / connect (no-ops when not enabled).
  void configure_server(zmq::socket_t& socket);
  void configure_client(zmq::socket_t& socket) const;

  // Clients refused so far: unknown keys or wrong secrets (refused_keys), and handshakes
  // that failed (another mechanism than this server's, wrong server key).
  uint64_t refused() const { return refused_keys_.load() + refused_handshakes_.load(); }
  uint64_t refused_keys() const { return refused_keys_.load(); }
  uint64_t refused_handshakes() const { return refused_handshakes_.load(); }
  uint64_t accepted() const { return accepted_.load(); }

 private:
  void serve();  // the ZAP handler and socket monitors (own thread)
  void answer_zap(zmq::socket_t& zap);
  void note_monitor_event(zmq::socket_t& monitor);

  enum class Mechanism { kNone, kCurve, kPlain };
  void start_zap_handler();
  bool plain_password_matches(const zmq::message_t& password) const;

  Mechanism mechanism_ = Mechanism::kNone;
  zmq::context_t* context_ = nullptr;
  std::string run_secret_;  // kPlain only
  std::optional<KeyPair> server_, client_;
  std::string server_public_key_;
  std::vector<std::string> allowed_;  // sorted

  std::unique_ptr<zmq::socket_t> zap_;  // bound in the constructor, then used by the thread only
  std::mutex mutex_;                    // guards new_monitors_
  std::vector<std::unique_ptr<zmq::socket_t>> new_monitors_;  // handed to the thread
  int monitors_made_ = 0;
  std::atomic<bool> stop_{false};
  std::atomic<uint64_t> refused_keys_{0}, refused_handshakes_{0}, accepted_{0};
  // The thread's: a client retrying every 100 ms, or a flood of them, must not flood the log.
  LogLimiter key_warnings_, handshake_warnings_;
  std::thread thread_;
};

}  // namespace polyak::bus
