// CURVE keys and client authentication: key files and their permissions, and live servers
// (a replay shard, a weights publisher) that let in allowed keys only.
#include "common/security.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <sys/stat.h>

#include <atomic>
#include <chrono>
#include <filesystem>
#include <fstream>
#include <memory>
#include <thread>

#include "common/bus.h"
#include "replay/sampler.h"
#include "replay/shard_server.h"
#include "replay/writer.h"
#include "tests/replay/flush_within.h"
#include "tests/replay/request_frames.h"
#include "tests/support/files.h"

namespace polyak::bus {
namespace {
namespace fs = std::filesystem;
using ::testing::AllOf;
using ::testing::HasSubstr;

constexpr int kReplyMs = 3000;    // an answer that must come
constexpr int kSilenceMs = 1500;  // how long an answer that must not come is awaited

class KeyFilesTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() / ("polyak-keys-" + std::to_string(getpid()));
    fs::remove_all(dir_);
    fs::create_directories(dir_);
    fs::permissions(dir_, fs::perms::owner_all);
  }
  void TearDown() override { fs::remove_all(dir_); }
  std::string path(const std::string& name) const { return (dir_ / name).string(); }
  std::string error_of(const std::function<void()>& fn) {
    try {
      fn();
    } catch (const std::exception& e) {
      return e.what();
    }
    return "(no error)";
  }
  fs::path dir_;
};

// Sends `frame` from a fresh DEALER to `endpoint`; the reply if one came within `ms`.
std::optional<zmq::message_t> reply_to(zmq::context_t& context, const std::string& endpoint, const Security& security,
                                       zmq::message_t frame, int ms) {
  zmq::socket_t dealer(context, zmq::socket_type::dealer);
  configure_socket(dealer);
  connect(dealer, endpoint, &security);
  (void)dealer.send(frame, zmq::send_flags::dontwait);
  zmq::pollitem_t item{dealer.handle(), 0, ZMQ_POLLIN, 0};
  if (poll(&item, 1, ms) <= 0) return std::nullopt;
  zmq::message_t reply;
  (void)dealer.recv(reply);
  return reply;
}

mode_t mode_of(const std::string& path) {
  struct stat st {};
  stat(path.c_str(), &st);
  return st.st_mode & 0777;
}

TEST_F(KeyFilesTest, KeygenWritesAPrivatePairAndAPublicKeyThatReadBack) {
  const KeyPair keys = generate_keypair();
  EXPECT_EQ(keys.public_key.size(), 40u);
  EXPECT_EQ(keys.secret_key.size(), 40u);
  EXPECT_NE(keys.public_key, keys.secret_key);
  write_keypair(path("a"), keys);
  EXPECT_EQ(mode_of(path("a.key")), 0600u);
  EXPECT_EQ(mode_of(path("a.pub")), 0644u);
  const KeyPair back = read_keypair(path("a.key"));
  EXPECT_EQ(back.public_key, keys.public_key);
  EXPECT_EQ(back.secret_key, keys.secret_key);
  EXPECT_EQ(read_public_key(path("a.pub")), keys.public_key);
  EXPECT_THAT(test::slurp(path("a.pub")), ::testing::Not(HasSubstr(keys.secret_key)));
  EXPECT_NE(generate_keypair().public_key, keys.public_key);
}

TEST_F(KeyFilesTest, KeygenNeverReplacesAKey) {
  write_keypair(path("a"), generate_keypair());
  const std::string before = test::slurp(path("a.key"));
  EXPECT_THAT(error_of([&] { write_keypair(path("a"), generate_keypair()); }), HasSubstr("exists"));
  EXPECT_EQ(test::slurp(path("a.key")), before);
}

TEST_F(KeyFilesTest, ASecretKeyReadableByGroupOrOthersIsRefused) {
  write_keypair(path("a"), generate_keypair());
  for (mode_t loose : {0640, 0604, 0660, 0644}) {
    chmod(path("a.key").c_str(), loose);
    EXPECT_THAT(error_of([&] { read_keypair(path("a.key")); }),
                AllOf(HasSubstr(path("a.key")), HasSubstr("owner only"), HasSubstr("chmod 600")))
        << std::oct << loose;
  }
  chmod(path("a.key").c_str(), 0400);
  EXPECT_NO_THROW(read_keypair(path("a.key")));
}

TEST_F(KeyFilesTest, MalformedOrMismatchedKeyFilesAreRefusedNamingTheFile) {
  const KeyPair a = generate_keypair(), b = generate_keypair();
  auto write_private = [&](const std::string& name, const std::string& text) {
    { std::ofstream(path(name)) << text; }
    chmod(path(name).c_str(), 0600);
  };
  write_private("mixed.key", "public-key = \"" + b.public_key + "\"\nsecret-key = \"" + a.secret_key + "\"\n");
  EXPECT_THAT(error_of([&] { read_keypair(path("mixed.key")); }), HasSubstr("does not belong"));
  write_private("short.key", "public-key = \"abc\"\nsecret-key = \"" + a.secret_key + "\"\n");
  EXPECT_THAT(error_of([&] { read_keypair(path("short.key")); }), AllOf(HasSubstr("short.key"), HasSubstr("Z85")));
  write_private("garbage.key", "\x01\x02 not toml [[[");
  EXPECT_THAT(error_of([&] { read_keypair(path("garbage.key")); }), AllOf(HasSubstr("garbage.key"), HasSubstr("malformed")));
  write_private("nosecret.key", "public-key = \"" + a.public_key + "\"\n");
  EXPECT_THAT(error_of([&] { read_keypair(path("nosecret.key")); }), HasSubstr("no secret-key"));
  EXPECT_THAT(error_of([&] { read_keypair(path("missing.key")); }), HasSubstr("missing.key"));
}

TEST_F(KeyFilesTest, AnAllowListMustBeADirectoryOfPubFilesOnlyItsOwnerCanWrite) {
  fs::create_directories(dir_ / "allowed");
  EXPECT_THAT(error_of([&] { read_allow_list(path("allowed")); }), HasSubstr("no .pub files"));
  const KeyPair a = generate_keypair(), b = generate_keypair();
  write_keypair(path("allowed/a"), a);
  write_keypair(path("allowed/b"), b);
  fs::remove(path("allowed/a.key"));  // a .key beside them is not read as allowed
  const auto keys = read_allow_list(path("allowed"));
  EXPECT_EQ(keys.size(), 2u);
  EXPECT_THAT(keys, ::testing::UnorderedElementsAre(a.public_key, b.public_key));
  chmod(path("allowed").c_str(), 0775);
  EXPECT_THAT(error_of([&] { read_allow_list(path("allowed")); }), AllOf(HasSubstr("others could add"), HasSubstr("0775")));
  chmod(path("allowed").c_str(), 0755);
  chmod(path("allowed/b.pub").c_str(), 0666);
  EXPECT_THAT(error_of([&] { read_allow_list(path("allowed")); }), AllOf(HasSubstr("b.pub"), HasSubstr("others could replace")));
  EXPECT_THAT(error_of([&] { read_allow_list(path("a.pub")); }), HasSubstr("not a directory"));
}

TEST_F(KeyFilesTest, ConfigErrorsNameTheSecurityKeyThatIsMissingOrWrong) {
  zmq::context_t context(1);
  RunConfig config;
  EXPECT_FALSE(Security::from_config(context, config, Role::kBoth)->enabled());  // curve off: plain
  config.security.curve = true;
  EXPECT_THAT(error_of([&] { Security::check_config(config, Role::kServer); }), HasSubstr("security.server_key"));
  write_keypair(path("server"), generate_keypair());
  config.security.server_key = path("server.key");
  EXPECT_THAT(error_of([&] { Security::check_config(config, Role::kServer); }), HasSubstr("security.allowed_clients"));
  EXPECT_THAT(error_of([&] { Security::check_config(config, Role::kClient); }), HasSubstr("security.client_key"));
  write_keypair(path("client"), generate_keypair());
  config.security.client_key = path("client.key");
  EXPECT_NO_THROW(Security::check_config(config, Role::kClient));  // server public key from server_key
  config.security.server_public_key = path("nowhere.pub");
  EXPECT_THAT(error_of([&] { Security::check_config(config, Role::kClient); }),
              AllOf(HasSubstr("security.server_public_key"), HasSubstr("nowhere.pub")));
  chmod(path("client.key").c_str(), 0644);
  EXPECT_THAT(error_of([&] { Security::check_config(config, Role::kClient); }),
              AllOf(HasSubstr("security.client_key"), HasSubstr("mode 0644")));
}

// ---- live servers -------------------------------------------------------------------

// A CURVE replay shard on loopback TCP whose allow-list holds `allowed_` only; clients with
// the allowed key, an unknown key, or no CURVE at all.
class CurveShardTest : public ::testing::Test {
 protected:
  void SetUp() override {
    server_security_ = std::make_unique<Security>(
        context_, server_keys_, std::vector<std::string>{allowed_.public_key, neighbour_.public_key}, std::nullopt, "");
    replay::ShardOptions o;
    o.endpoint = "tcp://127.0.0.1:*";
    o.capacity = 100;
    o.obs_dim = 3;
    o.action_dim = 1;
    o.min_size = 1;
    o.samples_per_insert = 1;
    o.error_buffer = 1e6;
    o.security = server_security_.get();
    shard_ = std::make_unique<replay::ShardServer>(context_, o);
    thread_ = std::thread([this] { shard_->run(stop_); });
  }
  void TearDown() override {
    stop_ = true;
    thread_.join();
  }
  // A client whose key pair is `keys` (nullopt: no CURVE).
  std::unique_ptr<Security> client(const std::optional<KeyPair>& keys) {
    if (!keys) return std::make_unique<Security>();
    return std::make_unique<Security>(context_, std::nullopt, std::vector<std::string>{}, keys, server_keys_.public_key);
  }
  // Sends `frame` from a fresh DEALER; true if any reply came within `ms`.
  bool answered(const Security& security, zmq::message_t frame, int ms) {
    return bool(reply_to(context_, shard_->endpoint(), security, std::move(frame), ms));
  }
  // Writes `n` transitions through a ReplayWriter with `security`; true if all were acknowledged.
  bool write(const Security& security, uint32_t actor, int n) {
    replay::WriterOptions w;
    w.endpoints = {shard_->endpoint()};
    w.actor_id = actor;
    w.obs_dim = 3;
    w.action_dim = 1;
    w.send_batch = 4;
    w.security = &security;
    replay::ReplayWriter writer(context_, w);
    const std::vector<float> obs{1, 2, 3};
    const float action = 0.5f;
    // As an actor does: hello first, then the transitions (waiting, bounded, while blocked).
    for (int tries = 0; !writer.welcomed() && tries < kSilenceMs / 20; ++tries) writer.wait(20);
    for (int i = 0; i < n; ++i) {
      for (int tries = 0; writer.blocked() && tries < kSilenceMs / 20; ++tries) writer.wait(20);
      if (writer.blocked()) return false;
      writer.add({obs, {&action, 1}, float(i), 0.9f, obs, false, false});
    }
    return replay::flush_within(writer, kSilenceMs) && writer.welcomed();
  }

  zmq::context_t context_{1};
  const KeyPair server_keys_ = generate_keypair();
  const KeyPair allowed_ = generate_keypair();
  const KeyPair stranger_ = generate_keypair();
  const KeyPair neighbour_ = generate_keypair();  // allowed too: another host's actors
  std::unique_ptr<Security> server_security_;
  std::unique_ptr<replay::ShardServer> shard_;
  std::atomic<bool> stop_{false};
  std::thread thread_;
};

TEST_F(CurveShardTest, AnAllowedClientInsertsSamplesAndReadsStats) {
  const auto allowed = client(allowed_);
  ASSERT_TRUE(write(*allowed, 0, 8));
  EXPECT_EQ(shard_->table().size(), 8);
  EXPECT_TRUE(answered(*allowed, replay::stats_frame(), kReplyMs));
  replay::SamplerOptions s;
  s.endpoints = {shard_->endpoint()};
  s.batch_size = 4;
  s.obs_dim = 3;
  s.action_dim = 1;
  s.security = allowed.get();
  replay::ReplaySampler sampler(context_, s);
  replay::Batch batch(3, 1, 4);
  EXPECT_TRUE(sampler.next(batch, kReplyMs));
  EXPECT_EQ(server_security_->refused(), 0u);
  EXPECT_GE(server_security_->accepted(), 3u);
}

TEST_F(CurveShardTest, AClientWithAnUnknownKeyCannotInsertSampleOrReadStatsAndIsCounted) {
  const auto stranger = client(stranger_);
  EXPECT_FALSE(write(*stranger, 1, 8));
  EXPECT_FALSE(answered(*stranger, replay::sample_frame(1, 4), kSilenceMs));
  EXPECT_FALSE(answered(*stranger, replay::stats_frame(), kSilenceMs));
  EXPECT_EQ(shard_->table().size(), 0);
  EXPECT_EQ(shard_->table().inserts(), 0);
  EXPECT_EQ(shard_->counters().samples, 0u);
  EXPECT_GE(server_security_->refused_keys(), 3u);
  EXPECT_EQ(server_security_->accepted(), 0u);
  // The shard still serves allowed clients, and reports the refusals.
  EXPECT_TRUE(write(*client(allowed_), 0, 4));
  EXPECT_EQ(shard_->table().size(), 4);
}

TEST_F(CurveShardTest, AClientWithoutCurveCannotInsertSampleOrReadStatsAndIsCounted) {
  const auto plain = client(std::nullopt);
  EXPECT_FALSE(write(*plain, 1, 8));
  EXPECT_FALSE(answered(*plain, replay::sample_frame(1, 4), kSilenceMs));
  EXPECT_FALSE(answered(*plain, replay::stats_frame(), kSilenceMs));
  EXPECT_EQ(shard_->table().inserts(), 0);
  EXPECT_EQ(shard_->counters().samples, 0u);
  EXPECT_GE(server_security_->refused_handshakes(), 3u);
  EXPECT_EQ(server_security_->accepted(), 0u);
}

TEST_F(CurveShardTest, AClientThatTrustsAnotherServerKeyGetsNoAnswer) {
  // The allowed client key, but the wrong server public key: the handshake cannot succeed
  // (the client would be talking to an impostor otherwise).
  const auto confused = std::make_unique<Security>(context_, std::nullopt, std::vector<std::string>{}, allowed_,
                                                   generate_keypair().public_key);
  EXPECT_FALSE(answered(*confused, replay::stats_frame(), kSilenceMs));
  EXPECT_EQ(shard_->table().inserts(), 0);
  EXPECT_GE(server_security_->refused_handshakes(), 1u);
}

TEST(CurvePublisherTest, OnlyAllowedSubscribersReceive) {
  zmq::context_t context(1);
  const KeyPair server = generate_keypair(), allowed = generate_keypair(), stranger = generate_keypair();
  Security serving(context, server, {allowed.public_key}, std::nullopt, "");
  zmq::socket_t pub(context, zmq::socket_type::xpub);
  configure_socket(pub);
  const std::string endpoint = bind(pub, "tcp://127.0.0.1:*", &serving);

  struct Subscriber {
    std::unique_ptr<Security> security;
    zmq::socket_t socket;
  };
  auto subscribe = [&](std::unique_ptr<Security> security) {
    Subscriber s{std::move(security), zmq::socket_t(context, zmq::socket_type::sub)};
    configure_socket(s.socket);
    s.socket.set(zmq::sockopt::subscribe, "");
    connect(s.socket, endpoint, s.security.get());
    return s;
  };
  auto good = subscribe(std::make_unique<Security>(context, std::nullopt, std::vector<std::string>{}, allowed, server.public_key));
  auto unknown = subscribe(std::make_unique<Security>(context, std::nullopt, std::vector<std::string>{}, stranger, server.public_key));
  auto plain = subscribe(std::make_unique<Security>());

  // Publish until the allowed subscriber has a message (its subscription takes a moment).
  zmq::message_t got;
  bool received = false;
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::milliseconds(kReplyMs);
  while (!received && std::chrono::steady_clock::now() < deadline) {
    (void)pub.send(zmq::buffer(std::string_view("weights")), zmq::send_flags::dontwait);
    zmq::message_t subscription;
    while (pub.recv(subscription, zmq::recv_flags::dontwait)) {
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
    received = bool(good.socket.recv(got, zmq::recv_flags::dontwait));
  }
  ASSERT_TRUE(received);
  EXPECT_EQ(got.to_string(), "weights");
  for (int i = 0; i < 20; ++i) {
    (void)pub.send(zmq::buffer(std::string_view("weights")), zmq::send_flags::dontwait);
    std::this_thread::sleep_for(std::chrono::milliseconds(25));
  }
  EXPECT_FALSE(unknown.socket.recv(got, zmq::recv_flags::dontwait));
  EXPECT_FALSE(plain.socket.recv(got, zmq::recv_flags::dontwait));
  EXPECT_GE(serving.refused_keys(), 1u);
  EXPECT_GE(serving.refused_handshakes(), 1u);
}

// What a reply says: "error: REASON", "welcome", or another kind's number.
std::string reply_text(zmq::message_t reply) {
  InboundMessage message(std::move(reply));
  auto r = message.root<proto::ReplayReply>();
  if (r.isError()) return std::string("error: ") + r.getError().getReason().cStr();
  if (r.isWelcome()) return "welcome";
  return "kind " + std::to_string(unsigned(r.which()));
}

TEST_F(CurveShardTest, AnotherAllowedClientCannotTakeAnActorsStreamOverAndTheWriterGoesOn) {
  const auto owner = client(allowed_);
  replay::WriterOptions w;
  w.endpoints = {shard_->endpoint()};
  w.actor_id = 0;
  w.obs_dim = 3;
  w.action_dim = 1;
  w.send_batch = 4;
  w.security = owner.get();
  replay::ReplayWriter writer(context_, w);
  const std::vector<float> obs{1, 2, 3};
  const float action = 0.5f;
  auto write_four = [&] {
    for (int i = 0; i < 4; ++i) writer.add({obs, {&action, 1}, float(i), 0.9f, obs, false, false});
    return replay::flush_within(writer, kReplyMs);
  };
  for (int tries = 0; !writer.welcomed() && tries < kReplyMs / 20; ++tries) writer.wait(20);
  ASSERT_TRUE(write_four());  // the stream is actor 0's key's

  // The neighbour (allowed, but not the stream's) says hello for actor 0 as a new process, then inserts.
  const auto neighbour = client(neighbour_);
  auto hello = reply_to(context_, shard_->endpoint(), *neighbour, replay::hello_frame(0, 424242), kReplyMs);
  ASSERT_TRUE(hello);
  const std::string said = reply_text(std::move(*hello));
  EXPECT_THAT(said, AllOf(HasSubstr("error: hello for actor 0 refused"), HasSubstr("belongs to the client that opened it"),
                          HasSubstr(neighbour_.public_key)));
  EXPECT_THAT(said, ::testing::Not(HasSubstr("welcome")));
  auto insert = reply_to(context_, shard_->endpoint(), *neighbour, replay::insert_frame(0, 1, 424242, 3, 1), kReplyMs);
  ASSERT_TRUE(insert);
  EXPECT_THAT(reply_text(std::move(*insert)), HasSubstr("error: insert for actor 0 refused"));
  EXPECT_EQ(shard_->counters().refused_takeovers, 2u);  // the hello and the insert
  EXPECT_EQ(shard_->table().size(), 4);                 // nothing of the neighbour's stored

  // The owner never hears of it: its next batches are acknowledged (a refused insert would throw).
  EXPECT_TRUE(write_four());
  EXPECT_EQ(shard_->table().size(), 8);
  // The neighbour's own actor id is its to claim.
  EXPECT_TRUE(write(*neighbour, 5, 4));
}

TEST_F(CurveShardTest, ARestartedActorWithTheSameKeyTakesItsStreamOver) {
  ASSERT_TRUE(write(*client(allowed_), 0, 4));  // one process of actor 0 ...
  ASSERT_TRUE(write(*client(allowed_), 0, 4));  // ... and its successor: a new incarnation, the same key
  EXPECT_EQ(shard_->table().size(), 8);
  EXPECT_EQ(shard_->counters().refused_takeovers, 0u);
}

// ---- the run secret (PLAIN) ---------------------------------------------------------

TEST_F(KeyFilesTest, ARunSecretIsPrivateRandomAndReadsBack) {
  write_run_secret(path("secret"));
  EXPECT_EQ(mode_of(path("secret")), 0600u);
  const std::string secret = read_run_secret(path("secret"));
  EXPECT_EQ(secret.size(), 64u);
  EXPECT_EQ(secret.find_first_not_of("0123456789abcdef"), std::string::npos);
  EXPECT_NE(generate_run_secret(), secret);
  EXPECT_THAT(error_of([&] { write_run_secret(path("secret")); }), AllOf(HasSubstr(path("secret")), HasSubstr("exists")));
  EXPECT_EQ(read_run_secret(path("secret")), secret);  // not replaced
}

TEST_F(KeyFilesTest, ARunSecretThatOthersCanReadIsASymlinkOrMalformedIsRefused) {
  write_run_secret(path("secret"));
  chmod(path("secret").c_str(), 0640);
  EXPECT_THAT(error_of([&] { read_run_secret(path("secret")); }), AllOf(HasSubstr("mode 0640"), HasSubstr("chmod 600")));
  chmod(path("secret").c_str(), 0600);
  fs::create_symlink(path("secret"), path("link"));
  EXPECT_THAT(error_of([&] { read_run_secret(path("link")); }), HasSubstr("symlink"));
  EXPECT_THAT(error_of([&] { write_run_secret(path("link")); }), HasSubstr(path("link")));  // never written through
  { std::ofstream(path("short")) << "abc\n"; }
  chmod(path("short").c_str(), 0600);
  EXPECT_THAT(error_of([&] { read_run_secret(path("short")); }), HasSubstr("64 hex characters"));
  EXPECT_THAT(error_of([&] { read_run_secret(path("missing")); }), HasSubstr(path("missing")));
  RunConfig config;
  config.security.secret_file = path("short");
  EXPECT_THAT(error_of([&] { Security::check_config(config, Role::kServer); }), HasSubstr("security.secret_file"));
}

// A replay shard whose connections must present the run secret (PLAIN).
class RunSecretShardTest : public CurveShardTest {
 protected:
  void SetUp() override {
    server_security_ = std::make_unique<Security>(context_, secret_, Role::kServer);
    replay::ShardOptions o;
    o.endpoint = "tcp://127.0.0.1:*";
    o.capacity = 100;
    o.obs_dim = 3;
    o.action_dim = 1;
    o.error_buffer = 1e6;
    o.security = server_security_.get();
    shard_ = std::make_unique<replay::ShardServer>(context_, o);
    thread_ = std::thread([this] { shard_->run(stop_); });
  }
  std::unique_ptr<Security> with_secret(const std::string& secret) {
    return std::make_unique<Security>(context_, secret, Role::kClient);
  }
  const std::string secret_ = generate_run_secret();
};

TEST_F(RunSecretShardTest, AClientWithTheSecretInsertsAndReadsStats) {
  const auto member = with_secret(secret_);
  ASSERT_TRUE(write(*member, 0, 8));
  EXPECT_EQ(shard_->table().size(), 8);
  EXPECT_TRUE(answered(*member, replay::stats_frame(), kReplyMs));
  EXPECT_EQ(server_security_->refused(), 0u);
  EXPECT_GE(server_security_->accepted(), 2u);
}

TEST_F(RunSecretShardTest, AClientWithAWrongSecretOrNoneGetsNoAnswerAtAllAndIsCounted) {
  ASSERT_TRUE(write(*with_secret(secret_), 0, 4));
  std::string wrong = secret_;
  wrong[10] = wrong[10] == 'a' ? 'b' : 'a';  // one character off
  for (const auto& stranger : {with_secret(wrong), with_secret(generate_run_secret())}) {
    EXPECT_FALSE(answered(*stranger, replay::hello_frame(0, 31337), kSilenceMs));  // no welcome, no error
    EXPECT_FALSE(answered(*stranger, replay::insert_frame(0, 0, 31337, 3, 1), kSilenceMs));
  }
  EXPECT_GE(server_security_->refused_keys(), 4u);  // (a refused client reconnects, and is refused again)
  EXPECT_FALSE(answered(Security(), replay::hello_frame(0, 31337), kSilenceMs));  // no mechanism at all
  EXPECT_GE(server_security_->refused_handshakes(), 1u);
  EXPECT_EQ(shard_->table().size(), 4);
  // Actor 0's stream is still its own: its successor continues it.
  EXPECT_TRUE(write(*with_secret(secret_), 0, 4));
  EXPECT_EQ(shard_->table().size(), 8);
}

}  // namespace
}  // namespace polyak::bus
