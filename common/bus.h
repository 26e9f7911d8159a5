// The message bus: ZeroMQ sockets carrying one Cap'n Proto message per single-part frame.
//
// Endpoints are strings, so one code path serves threads (inproc://), processes on one
// host (ipc://, tcp://127.0.0.1) and many hosts (tcp://host:port).
//
// Inbound bytes are never trusted: frames are read with tight ReaderOptions, checked for
// size and alignment (ZeroMQ does not promise 8-byte alignment, Cap'n Proto needs it: an
// unaligned frame is copied into aligned storage), and any decoding failure surfaces as
// BadMessage, which servers turn into an error reply.
#pragma once

#include <capnp/message.h>
#include <capnp/serialize.h>

#include <cstdint>
#include <optional>
#include <span>
#include <stdexcept>
#include <string>
#include <string_view>
#include <vector>
#include <zmq.hpp>

namespace polyak::bus {

// Largest message any socket accepts (ZMQ_MAXMSGSIZE); larger ones drop the connection.
inline constexpr int64_t kMaxMessageBytes = 256ll << 20;

// Limits for reading an untrusted message of `words` 8-byte words: the traversal limit (8x
// the message, plus 64 Ki words) bounds the work an amplification attack can cause,
// nesting bounds recursion.
capnp::ReaderOptions reader_options(size_t words);

// A message that could not be decoded or failed validation; what() says why.
struct BadMessage : std::runtime_error {
  using std::runtime_error::runtime_error;
};

// Throws std::invalid_argument unless `endpoint` is tcp://HOST:PORT, ipc://PATH or
// inproc://NAME, naming the allowed forms.
void check_endpoint(std::string_view endpoint);

// Serialises a built message into one ZeroMQ frame (a single copy, into the frame).
zmq::message_t to_frame(capnp::MessageBuilder& message);

// A received frame opened for reading. Owns the frame (and an aligned copy when needed).
// Throws BadMessage for frames that are empty, not a whole number of words, or whose
// segment table is invalid. Field access on the root can still throw kj::Exception for
// corrupt pointers: decode inside try/catch (see decode()).
class InboundMessage {
 public:
  explicit InboundMessage(zmq::message_t frame);
  InboundMessage(const InboundMessage&) = delete;
  InboundMessage& operator=(const InboundMessage&) = delete;

  template <class T>
  typename T::Reader root() {
    return reader_->getRoot<T>();
  }
  size_t size_bytes() const { return frame_.size(); }
  // The frame as received (e.g. to journal it).
  std::span<const std::byte> bytes() const { return {static_cast<const std::byte*>(frame_.data()), frame_.size()}; }

 private:
  zmq::message_t frame_;
  kj::Array<capnp::word> aligned_;  // used only when the frame is unaligned
  std::optional<capnp::FlatArrayMessageReader> reader_;
};

// Runs `fn` (which reads a Cap'n Proto message) and turns Cap'n Proto's exceptions for
// corrupt input into BadMessage.
template <class Fn>
auto decode(Fn&& fn) -> decltype(fn());

// Reusable zeroed memory for the first segment of messages built in a loop, so that
// building a message of up to `bytes` allocates nothing (MallocMessageBuilder re-zeroes
// what it used when it is destroyed).
class MessageScratch {
 public:
  explicit MessageScratch(size_t bytes);
  kj::ArrayPtr<capnp::word> first_segment() { return words_.asPtr(); }
  size_t size_bytes() const { return words_.size() * sizeof(capnp::word); }

 private:
  kj::Array<capnp::word> words_;  // (capnp::word is not copyable: no std::vector of it)
};

// Socket options every Polyak socket gets: no linger on close beyond `linger_ms`,
// ZMQ_MAXMSGSIZE, high-water marks and ZMTP heartbeats (1 s interval, 5 s timeout).
void configure_socket(zmq::socket_t& socket, int send_hwm = 1000, int recv_hwm = 1000,
                      int linger_ms = 0);

class Security;  // common/security.h

// Binds and returns the endpoint actually bound (resolves tcp://host:* to the port chosen).
// With `security` (CURVE enabled), the socket is a CURVE server that lets in allowed
// clients only.
std::string bind(zmq::socket_t& socket, const std::string& endpoint, Security* security = nullptr);
// Connects; with `security` (CURVE enabled), as a CURVE client with this process's key.
void connect(zmq::socket_t& socket, const std::string& endpoint, const Security* security = nullptr);

// zmq::poll that treats a signal's interruption (EINTR) as "nothing ready": the caller's
// loop then sees its stop flag. Returns the number of ready items.
int poll(zmq::pollitem_t* items, size_t count, int timeout_ms);

// Splits "a,b,c" into endpoints and checks each.
std::vector<std::string> split_endpoints(std::string_view list);

}  // namespace polyak::bus

#include "common/bus_inl.h"
