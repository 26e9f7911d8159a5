#include "common/bus.h"

#include <kj/array.h>
#include <kj/io.h>

#include <cstring>

#include "common/security.h"

namespace polyak::bus {

capnp::ReaderOptions reader_options(size_t words) {
  capnp::ReaderOptions options;
  // Readers go over a message a few times (validate, then copy), never more: a list that
  // claims 2^29 empty elements in a few bytes is refused instead of walked.
  options.traversalLimitInWords = 8 * uint64_t(words) + (uint64_t(1) << 16);
  options.nestingLimit = 16;  // our schemas nest at most 4 deep
  return options;
}

void check_endpoint(std::string_view endpoint) {
  auto starts = [&](std::string_view p) { return endpoint.substr(0, p.size()) == p; };
  bool ok = false;
  if (starts("tcp://")) {
    const auto rest = endpoint.substr(6);
    const auto colon = rest.rfind(':');
    ok = colon != std::string_view::npos && colon > 0 && colon + 1 < rest.size();
  } else if (starts("ipc://")) {
    ok = endpoint.size() > 6;
  } else if (starts("inproc://")) {
    ok = endpoint.size() > 9;
  }
  if (!ok) {
    throw std::invalid_argument("invalid endpoint '" + std::string(endpoint) +
                                "': expected tcp://HOST:PORT (PORT may be * to bind any), "
                                "ipc://PATH or inproc://NAME");
  }
}

zmq::message_t to_frame(capnp::MessageBuilder& message) {
  auto segments = message.getSegmentsForOutput();
  const size_t words = capnp::computeSerializedSizeInWords(segments);
  zmq::message_t frame(words * sizeof(capnp::word));
  kj::ArrayOutputStream out(kj::arrayPtr(static_cast<kj::byte*>(frame.data()), frame.size()));
  capnp::writeMessage(out, segments);
  return frame;
}

InboundMessage::InboundMessage(zmq::message_t frame) : frame_(std::move(frame)) {
  const size_t bytes = frame_.size();
  if (bytes == 0) throw BadMessage("empty frame");
  if (bytes % sizeof(capnp::word) != 0) {
    throw BadMessage("frame of " + std::to_string(bytes) +
                     " bytes is not a whole number of 8-byte words");
  }
  const capnp::word* words = static_cast<const capnp::word*>(frame_.data());
  if (reinterpret_cast<uintptr_t>(words) % alignof(capnp::word) != 0) {
    aligned_ = kj::heapArray<capnp::word>(bytes / sizeof(capnp::word));
    std::memcpy(static_cast<void*>(aligned_.begin()), frame_.data(), bytes);
    words = aligned_.begin();
  }
  try {
    reader_.emplace(kj::arrayPtr(words, bytes / sizeof(capnp::word)), reader_options(bytes / sizeof(capnp::word)));
  } catch (const kj::Exception& e) {
    throw BadMessage(std::string("invalid Cap'n Proto framing: ") + e.getDescription().cStr());
  }
}

MessageScratch::MessageScratch(size_t bytes) : words_(kj::heapArray<capnp::word>(bytes / sizeof(capnp::word) + 1)) {
  std::memset(static_cast<void*>(words_.begin()), 0, words_.size() * sizeof(capnp::word));
}

void configure_socket(zmq::socket_t& socket, int send_hwm, int recv_hwm, int linger_ms) {
  socket.set(zmq::sockopt::linger, linger_ms);
  socket.set(zmq::sockopt::maxmsgsize, kMaxMessageBytes);
  socket.set(zmq::sockopt::sndhwm, send_hwm);
  socket.set(zmq::sockopt::rcvhwm, recv_hwm);
  // ZMTP heartbeats: a peer that stops answering (a host gone without closing its
  // connections) is noticed within seconds and the connection re-established, instead of
  // waiting on TCP's own timeouts.
  socket.set(zmq::sockopt::heartbeat_ivl, 1000);
  socket.set(zmq::sockopt::heartbeat_timeout, 5000);
  socket.set(zmq::sockopt::heartbeat_ttl, 5000);
}

std::string bind(zmq::socket_t& socket, const std::string& endpoint, Security* security) {
  check_endpoint(endpoint);
  if (security) security->configure_server(socket);
  try {
    socket.bind(endpoint);
  } catch (const zmq::error_t& e) {
    throw std::runtime_error("cannot bind " + endpoint + ": " + e.what());
  }
  return socket.get(zmq::sockopt::last_endpoint);
}

void connect(zmq::socket_t& socket, const std::string& endpoint, const Security* security) {
  check_endpoint(endpoint);
  if (security) security->configure_client(socket);
  try {
    socket.connect(endpoint);
  } catch (const zmq::error_t& e) {
    throw std::runtime_error("cannot connect to " + endpoint + ": " + e.what());
  }
}

int poll(zmq::pollitem_t* items, size_t count, int timeout_ms) {
  try {
    return zmq::poll(items, count, std::chrono::milliseconds(timeout_ms));
  } catch (const zmq::error_t& e) {
    if (e.num() == EINTR) return 0;
    throw;
  }
}

std::vector<std::string> split_endpoints(std::string_view list) {
  std::vector<std::string> out;
  size_t start = 0;
  while (start <= list.size()) {
    const size_t comma = list.find(',', start);
    const auto item = list.substr(start, comma == std::string_view::npos ? list.npos : comma - start);
    if (!item.empty()) {
      check_endpoint(item);
      out.emplace_back(item);
    }
    if (comma == std::string_view::npos) break;
    start = comma + 1;
  }
  if (out.empty()) throw std::invalid_argument("empty endpoint list");
  return out;
}

}  // namespace polyak::bus
