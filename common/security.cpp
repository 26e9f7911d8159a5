#include "common/security.h"

#include <spdlog/spdlog.h>
#include <fcntl.h>
#include <sys/random.h>
#include <sys/stat.h>
#include <unistd.h>
#include <zmq.h>

#include <algorithm>
#include <cctype>
#include <array>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <toml++/toml.h>

namespace polyak::bus {
namespace {
namespace fs = std::filesystem;

constexpr size_t kZ85Length = 40;  // a 32-byte key in Z85 (ZeroMQ RFC 32)

bool valid_z85_key(const std::string& key) {
  std::array<uint8_t, 32> raw{};
  return key.size() == kZ85Length && zmq_z85_decode(raw.data(), key.c_str()) != nullptr;
}

std::string mode_string(mode_t mode) {
  char text[8];
  std::snprintf(text, sizeof text, "%04o", unsigned(mode & 07777));
  return text;
}

// The mode of `path`; throws unless it exists and belongs to this user (or root): a file
// someone else owns, they can change.
mode_t mode_of(const std::string& path) {
  struct stat st {};
  if (::stat(path.c_str(), &st) != 0) throw std::runtime_error("cannot read key file " + path + ": " + std::strerror(errno));
  if (st.st_uid != ::getuid() && st.st_uid != 0) {
    throw std::runtime_error(path + " belongs to user " + std::to_string(st.st_uid) + ", not to this user (" +
                             std::to_string(::getuid()) + ") or root: its owner could change the keys");
  }
  return st.st_mode;
}

toml::table parse_key_file(const std::string& path) {
  try {
    return toml::parse_file(path);
  } catch (const toml::parse_error& e) {
    throw std::runtime_error("key file " + path + " is malformed: " + std::string(e.description()) +
                             " (write key files with `polyak keygen`)");
  }
}

std::string key_field(const toml::table& file, const std::string& path, const char* field) {
  const auto value = file[field].value<std::string>();
  if (!value) throw std::runtime_error("key file " + path + " has no " + field + " (write key files with `polyak keygen`)");
  if (!valid_z85_key(*value)) {
    throw std::runtime_error("key file " + path + ": " + field + " is not a 40-character Z85 CURVE key");
  }
  return *value;
}

void write_file(const std::string& path, const std::string& text, mode_t mode) {
  // O_EXCL: never replace a key or secret someone depends on; O_NOFOLLOW: nor write through
  // a symlink planted at `path`.
  const int fd = ::open(path.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_NOFOLLOW | O_CLOEXEC, mode);
  if (fd < 0) throw std::runtime_error("cannot create " + path + ": " + std::strerror(errno));
  errno = 0;
  const bool ok = ::write(fd, text.data(), text.size()) == ssize_t(text.size()) && ::fsync(fd) == 0;
  const int err = errno;  // a short write leaves errno as it was: then say so
  ::close(fd);
  if (!ok) throw std::runtime_error("cannot write " + path + ": " + (err != 0 ? std::strerror(err) : "short write"));
}

std::string frame_text(const zmq::message_t& frame) { return std::string(static_cast<const char*>(frame.data()), frame.size()); }

constexpr size_t kSecretBytes = 32;
constexpr size_t kSecretHexLength = 2 * kSecretBytes;
// ZAP carries PLAIN's user name; every role of a run presents this one, the password is what counts.
constexpr std::string_view kPlainUser = "polyak-run";

bool is_hex(const std::string& text) {
  return std::all_of(text.begin(), text.end(), [](char c) { return std::isxdigit(static_cast<unsigned char>(c)) != 0; });
}

}  // namespace

std::string generate_run_secret() {
  std::array<uint8_t, kSecretBytes> raw{};
  for (size_t got = 0; got < raw.size();) {
    const ssize_t n = ::getrandom(raw.data() + got, raw.size() - got, 0);
    if (n < 0 && errno == EINTR) continue;
    if (n < 0) throw std::runtime_error(std::string("cannot draw a run secret (getrandom): ") + std::strerror(errno));
    got += size_t(n);
  }
  std::string hex;
  for (const uint8_t byte : raw) hex += fmt::format("{:02x}", byte);
  return hex;
}

void write_run_secret(const std::string& path) { write_file(path, generate_run_secret() + "\n", 0600); }

std::string read_run_secret(const std::string& path) {
  // O_NONBLOCK: a FIFO planted at `path` must not block the open; it is refused below.
  const int fd = ::open(path.c_str(), O_RDONLY | O_NOFOLLOW | O_CLOEXEC | O_NONBLOCK);
  if (fd < 0) {
    throw std::runtime_error("cannot read the run secret " + path + ": " + std::strerror(errno) +
                             (errno == ELOOP ? " (it is a symlink; a run secret must be a plain file)" : ""));
  }
  struct stat st {};
  std::string text(kSecretHexLength + 2, '\0');
  const bool stat_ok = ::fstat(fd, &st) == 0;
  if (stat_ok && !S_ISREG(st.st_mode)) {
    ::close(fd);
    throw std::runtime_error("run secret " + path + " is not a plain file");
  }
  const ssize_t n = stat_ok ? ::read(fd, text.data(), text.size()) : -1;
  ::close(fd);
  if (!stat_ok || n < 0) throw std::runtime_error("cannot read the run secret " + path + ": " + std::strerror(errno));
  if (st.st_uid != ::getuid()) {
    throw std::runtime_error("run secret " + path + " belongs to user " + std::to_string(st.st_uid) + ", not to this user (" +
                             std::to_string(::getuid()) + "): its owner could hand it to anyone");
  }
  if (st.st_mode & 0077) {
    throw std::runtime_error("run secret " + path + " has mode " + mode_string(st.st_mode) +
                             ": it must be readable by its owner only (chmod 600 " + path + ")");
  }
  text.resize(size_t(n));
  while (!text.empty() && (text.back() == '\n' || text.back() == '\r')) text.pop_back();
  if (text.size() != kSecretHexLength || !is_hex(text)) {
    throw std::runtime_error("run secret " + path + " does not hold " + std::to_string(kSecretHexLength) +
                             " hex characters (`polyak train` writes it; remove it to have a new one made)");
  }
  return text;
}

KeyPair generate_keypair() {
  char pub[kZ85Length + 1], sec[kZ85Length + 1];
  if (zmq_curve_keypair(pub, sec) != 0) {
    throw std::runtime_error(std::string("cannot make a CURVE key pair: ") + zmq_strerror(zmq_errno()));
  }
  return {pub, sec};
}

void write_keypair(const std::string& path, const KeyPair& keys) {
  for (const char* ext : {".key", ".pub"}) {
    if (fs::exists(path + ext)) throw std::runtime_error(path + ext + " exists: not replacing a key (remove it first)");
  }
  write_file(path + ".key",
             "# Polyak CURVE key pair (polyak keygen). Secret: keep this file private (mode 0600).\n"
             "public-key = \"" + keys.public_key + "\"\nsecret-key = \"" + keys.secret_key + "\"\n",
             0600);
  write_file(path + ".pub", "# Polyak CURVE public key (polyak keygen): give it to the servers' allow-list.\npublic-key = \"" +
                                keys.public_key + "\"\n",
             0644);
}

KeyPair read_keypair(const std::string& path) {
  const mode_t mode = mode_of(path);
  if (mode & 0077) {
    throw std::runtime_error("key file " + path + " has mode " + mode_string(mode) +
                             ": a secret key must be readable by its owner only (chmod 600 " + path + ")");
  }
  const auto file = parse_key_file(path);
  KeyPair keys{key_field(file, path, "public-key"), key_field(file, path, "secret-key")};
  char derived[kZ85Length + 1];
  if (zmq_curve_public(derived, keys.secret_key.c_str()) != 0 || keys.public_key != derived) {
    throw std::runtime_error("key file " + path + ": public-key does not belong to secret-key");
  }
  return keys;
}

std::string read_public_key(const std::string& path) {
  mode_of(path);  // names the file if it is missing
  return key_field(parse_key_file(path), path, "public-key");
}

std::vector<std::string> read_allow_list(const std::string& dir) {
  if (!fs::is_directory(dir)) throw std::runtime_error("allow-list " + dir + " is not a directory of .pub files");
  const mode_t mode = mode_of(dir);
  if (mode & 0022) {
    throw std::runtime_error("allow-list " + dir + " has mode " + mode_string(mode) +
                             ": others could add keys to it (chmod go-w " + dir + ")");
  }
  std::vector<std::string> keys;
  for (const auto& entry : fs::directory_iterator(dir)) {
    if (entry.path().extension() != ".pub") continue;
    const std::string path = entry.path().string();
    const mode_t m = mode_of(path);
    if (m & 0022) {
      throw std::runtime_error("allowed key " + path + " has mode " + mode_string(m) + ": others could replace it (chmod go-w " +
                               path + ")");
    }
    keys.push_back(read_public_key(path));
  }
  if (keys.empty()) throw std::runtime_error("allow-list " + dir + " holds no .pub files: no client could connect");
  std::sort(keys.begin(), keys.end());
  return keys;
}

Security::Security(zmq::context_t& context, std::optional<KeyPair> server, std::vector<std::string> allowed,
                   std::optional<KeyPair> client, std::string server_public_key)
    : mechanism_(Mechanism::kCurve),
      context_(&context),
      server_(std::move(server)),
      client_(std::move(client)),
      server_public_key_(std::move(server_public_key)),
      allowed_(std::move(allowed)) {
  std::sort(allowed_.begin(), allowed_.end());
  if (server_) start_zap_handler();
}

Security::Security(zmq::context_t& context, std::string run_secret, Role role)
    : mechanism_(Mechanism::kPlain), context_(&context), run_secret_(std::move(run_secret)) {
  if (run_secret_.empty()) throw std::invalid_argument("a PLAIN Security needs a run secret");
  if (role != Role::kClient) start_zap_handler();
}

void Security::start_zap_handler() {
  // The handler's endpoint is fixed by RFC 27; one per context.
  zap_ = std::make_unique<zmq::socket_t>(*context_, zmq::socket_type::rep);
  zap_->set(zmq::sockopt::linger, 0);
  try {
    zap_->bind("inproc://zeromq.zap.01");
  } catch (const zmq::error_t& e) {
    throw std::runtime_error(std::string("cannot start the ZAP handler: ") + e.what());
  }
  thread_ = std::thread([this] { serve(); });
}

Security::~Security() {
  stop_ = true;
  if (thread_.joinable()) thread_.join();
}

void Security::configure_server(zmq::socket_t& socket) {
  if (mechanism_ == Mechanism::kNone) return;
  if (!zap_) throw std::logic_error("this Security does not serve: it cannot bind a CURVE or PLAIN socket");
  if (mechanism_ == Mechanism::kCurve) {
    socket.set(zmq::sockopt::curve_server, 1);
    socket.set(zmq::sockopt::curve_secretkey, server_->secret_key);
  } else {
    socket.set(zmq::sockopt::plain_server, 1);
  }
  socket.set(zmq::sockopt::zap_domain, "polyak");
  // A monitor reports handshakes that never reach the ZAP handler (a client of another
  // mechanism, or with the wrong server key).
  const std::string endpoint = "inproc://polyak-monitor-" + std::to_string(reinterpret_cast<uintptr_t>(this)) + "-" +
                               std::to_string(monitors_made_++);
  if (zmq_socket_monitor(socket.handle(), endpoint.c_str(),
                         ZMQ_EVENT_HANDSHAKE_FAILED_PROTOCOL | ZMQ_EVENT_HANDSHAKE_FAILED_NO_DETAIL) != 0) {
    throw std::runtime_error(std::string("cannot monitor a CURVE socket: ") + zmq_strerror(zmq_errno()));
  }
  auto monitor = std::make_unique<zmq::socket_t>(*context_, zmq::socket_type::pair);
  monitor->set(zmq::sockopt::linger, 0);
  monitor->connect(endpoint);
  std::lock_guard lock(mutex_);
  new_monitors_.push_back(std::move(monitor));
}

void Security::configure_client(zmq::socket_t& socket) const {
  if (mechanism_ == Mechanism::kNone) return;
  if (mechanism_ == Mechanism::kPlain) {
    socket.set(zmq::sockopt::plain_username, kPlainUser);
    socket.set(zmq::sockopt::plain_password, run_secret_);
    return;
  }
  if (!client_) throw std::logic_error("this process has no client key: it cannot connect a CURVE socket");
  socket.set(zmq::sockopt::curve_serverkey, server_public_key_);
  socket.set(zmq::sockopt::curve_publickey, client_->public_key);
  socket.set(zmq::sockopt::curve_secretkey, client_->secret_key);
}

void Security::serve() try {
  std::vector<std::unique_ptr<zmq::socket_t>> monitors;
  std::vector<zmq::pollitem_t> items;
  while (!stop_.load()) {
    {
      std::lock_guard lock(mutex_);
      for (auto& m : new_monitors_) monitors.push_back(std::move(m));
      new_monitors_.clear();
    }
    items.assign(1, zmq::pollitem_t{zap_->handle(), 0, ZMQ_POLLIN, 0});
    for (auto& m : monitors) items.push_back({m->handle(), 0, ZMQ_POLLIN, 0});
    try {
      zmq::poll(items.data(), items.size(), std::chrono::milliseconds(50));
    } catch (const zmq::error_t& e) {
      if (e.num() == EINTR) continue;
      if (e.num() == ETERM) break;
      throw;
    }
    try {
      if (items[0].revents & ZMQ_POLLIN) answer_zap(*zap_);
      for (size_t i = 0; i < monitors.size(); ++i) {
        if (items[i + 1].revents & ZMQ_POLLIN) note_monitor_event(*monitors[i]);
      }
    } catch (const zmq::error_t& e) {
      // A signal (Ctrl-C reaches every thread) interrupted a call: that handshake's client
      // is not answered and retries; anything else is a failure of the handler.
      if (e.num() != EINTR) throw;
    }
  }
  // zap_ stays bound until ~Security: unbound, libzmq would let any CURVE client in.
} catch (const std::exception& e) {
  // A handler that no longer answers shuts every client out, silently, and one that is
  // gone lets every client in: end the process loudly (the launcher restarts it).
  spdlog::critical("the ZAP handler failed: {}; stopping", e.what());
  std::abort();
}

bool Security::plain_password_matches(const zmq::message_t& password) const {
  // Constant time in the secret's content: a client cannot find it byte by byte by timing
  // refusals. Its length is public (always 64).
  if (password.size() != run_secret_.size()) return false;
  const auto* given = static_cast<const unsigned char*>(password.data());
  unsigned char difference = 0;
  for (size_t i = 0; i < run_secret_.size(); ++i) difference |= given[i] ^ static_cast<unsigned char>(run_secret_[i]);
  return difference == 0;
}

namespace {

// What the ZAP handler decided about one handshake: let in as `user_id`, or refused for `why`.
struct ZapVerdict {
  bool allowed = false;
  std::string user_id;  // CURVE: the client's public key (Z85), which the shard binds streams to
  std::string why;
};

}  // namespace

void Security::answer_zap(zmq::socket_t& zap) {
  // Request (RFC 27): version, request id, domain, address, routing id, mechanism, credentials.
  std::vector<zmq::message_t> request;
  do {
    zmq::message_t part;
    if (!zap.recv(part, zmq::recv_flags::dontwait)) break;
    request.push_back(std::move(part));
  } while (request.back().more());
  const bool well_formed = request.size() >= 6 && frame_text(request[0]) == "1.0";
  const std::string mechanism = request.size() > 5 ? frame_text(request[5]) : "";
  const std::string address = request.size() > 3 ? frame_text(request[3]) : "?";
  ZapVerdict v;
  if (mechanism_ == Mechanism::kCurve) {
    if (well_formed && mechanism == "CURVE" && request.size() >= 7 && request[6].size() == 32) {
      char z85[kZ85Length + 1];
      zmq_z85_encode(z85, static_cast<const uint8_t*>(request[6].data()), 32);
      v.user_id = z85;
      v.allowed = std::binary_search(allowed_.begin(), allowed_.end(), v.user_id);
      v.why = "public key " + v.user_id + " is not on the allow-list (security.allowed_clients)";
    } else {
      v.why = "mechanism " + mechanism + " is not CURVE";
    }
  } else if (well_formed && mechanism == "PLAIN" && request.size() >= 8) {
    v.allowed = plain_password_matches(request[7]);
    v.user_id = std::string(kPlainUser);
    v.why = "it does not present this run's secret (security.secret_file)";
  } else {
    v.why = "mechanism " + mechanism + " is not PLAIN with the run secret";
  }
  if (v.allowed) {
    ++accepted_;
  } else {
    const uint64_t n = ++refused_keys_;
    if (key_warnings_.admit()) {
      spdlog::warn("refused a client from {}: {} (refusal {}){}", address, v.why, n, key_warnings_.unmentioned());
    }
  }
  zap.send(zmq::buffer(std::string_view("1.0")), zmq::send_flags::sndmore);
  if (request.size() > 1) {
    zap.send(request[1], zmq::send_flags::sndmore);
  } else {
    zap.send(zmq::message_t(), zmq::send_flags::sndmore);
  }
  zap.send(zmq::buffer(std::string_view(v.allowed ? "200" : "400")), zmq::send_flags::sndmore);
  zap.send(zmq::buffer(std::string_view(v.allowed ? "OK" : "client not allowed")), zmq::send_flags::sndmore);
  zap.send(zmq::buffer(v.allowed ? v.user_id : std::string()), zmq::send_flags::sndmore);  // user id
  zap.send(zmq::message_t(), zmq::send_flags::none);                                         // metadata
}

void Security::note_monitor_event(zmq::socket_t& monitor) {
  // A monitor event: [uint16 event, uint32 value] then the endpoint (libzmq's zmq_socket_monitor).
  zmq::message_t head, endpoint;
  if (!monitor.recv(head, zmq::recv_flags::dontwait)) return;
  if (head.more()) (void)monitor.recv(endpoint, zmq::recv_flags::dontwait);
  if (head.size() < 6) return;
  uint16_t event = 0;
  uint32_t value = 0;
  std::memcpy(&event, head.data(), 2);
  std::memcpy(&value, static_cast<const char*>(head.data()) + 2, 4);
  const uint64_t n = ++refused_handshakes_;
  if (handshake_warnings_.admit()) {
    std::string why;
    if (event == ZMQ_EVENT_HANDSHAKE_FAILED_NO_DETAIL) {
      why = std::string("its handshake broke off (") + std::strerror(int(value)) + ")";
    } else if (value == ZMQ_PROTOCOL_ERROR_ZMTP_MECHANISM_MISMATCH) {
      why = mechanism_ == Mechanism::kCurve ? "it does not use CURVE"
                                            : "it does not use PLAIN with the run secret (security.secret_file)";
    } else if (mechanism_ == Mechanism::kCurve) {
      why = fmt::format("its CURVE handshake failed (protocol error 0x{:x}; a client that holds another server "
                        "public key fails so)", value);
    } else {
      why = fmt::format("its PLAIN handshake failed (protocol error 0x{:x})", value);
    }
    spdlog::warn("refused a client on {}: {} (refusal {}){}", frame_text(endpoint), why, n,
                 handshake_warnings_.unmentioned());
  }
}

namespace {

KeyPair keypair_for(const std::string& key, const std::string& path) {
  if (path.empty()) {
    throw ConfigError("security.curve is true: set security." + key + " to a key file (make one with `polyak keygen PATH`)");
  }
  try {
    return read_keypair(path);
  } catch (const std::runtime_error& e) {
    throw ConfigError("security." + key + ": " + e.what());
  }
}

struct Keys {
  std::optional<KeyPair> server, client;
  std::vector<std::string> allowed;
  std::string server_public;
};

Keys load_keys(const RunConfig& config, Role role) {
  const auto& s = config.security;
  Keys k;
  const bool serves = role != Role::kClient, connects = role != Role::kServer;
  if (serves) {
    k.server = keypair_for("server_key", s.server_key);
    if (s.allowed_clients.empty()) {
      throw ConfigError("security.curve is true: set security.allowed_clients to a directory of the clients' .pub files");
    }
    try {
      k.allowed = read_allow_list(s.allowed_clients);
    } catch (const std::runtime_error& e) {
      throw ConfigError(std::string("security.allowed_clients: ") + e.what());
    }
  }
  if (connects) {
    k.client = keypair_for("client_key", s.client_key);
    // On one host the servers' pair is at hand; elsewhere only its .pub file.
    const bool own = s.server_public_key.empty();
    const std::string& path = own ? s.server_key : s.server_public_key;
    if (path.empty()) throw ConfigError("security.curve is true: set security.server_public_key to the servers' .pub file");
    try {
      k.server_public = read_public_key(path);
    } catch (const std::runtime_error& e) {
      throw ConfigError(std::string(own ? "security.server_key: " : "security.server_public_key: ") + e.what());
    }
  }
  return k;
}

}  // namespace

namespace {

std::string run_secret_for(const RunConfig& config) {
  try {
    return read_run_secret(config.security.secret_file);
  } catch (const std::runtime_error& e) {
    throw ConfigError(std::string("security.secret_file: ") + e.what());
  }
}

}  // namespace

std::unique_ptr<Security> Security::from_config(zmq::context_t& context, const RunConfig& config, Role role) {
  if (!config.security.curve) {
    // CURVE authenticates on its own; the secret is for runs without it.
    if (config.security.secret_file.empty()) return std::make_unique<Security>();
    return std::make_unique<Security>(context, run_secret_for(config), role);
  }
  auto k = load_keys(config, role);
  return std::make_unique<Security>(context, std::move(k.server), std::move(k.allowed), std::move(k.client),
                                    std::move(k.server_public));
}

void Security::check_config(const RunConfig& config, Role role) {
  if (config.security.curve) {
    load_keys(config, role);
  } else if (!config.security.secret_file.empty()) {
    (void)run_secret_for(config);
  }
}

}  // namespace polyak::bus
