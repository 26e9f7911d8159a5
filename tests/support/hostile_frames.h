// Test helpers: hostile frames made by hand (garbage, truncation, pointer cycles, huge list
// claims, other union members), for the tests that replay them against each decoder.
//
// They edit single-segment Cap'n Proto messages as MallocMessageBuilder lays them out: a
// one-word segment table, the root pointer, then the root struct (data words first).
#pragma once

#include <cstdint>
#include <cstring>
#include <stdexcept>
#include <string>
#include <zmq.hpp>

namespace polyak::test {

// One message of a hostile corpus: its bytes, and what the refusal must name.
struct HostileMessage {
  std::string name;
  std::string bytes;
  std::string problem;
};

inline std::string bytes_of(const zmq::message_t& frame) { return {static_cast<const char*>(frame.data()), frame.size()}; }
inline zmq::message_t frame_of(const std::string& bytes) { return zmq::message_t(bytes.data(), bytes.size()); }

// Text that is no Cap'n Proto message (a whole number of words, so it fails on framing).
inline std::string garbage() { return "this is certainly not a Cap'n Proto message, just text!!"; }

// The first `words` words of `frame`: its segment table then claims more than is there.
inline std::string truncated(const std::string& frame, size_t words) { return frame.substr(0, words * 8); }

inline uint64_t word_at(const std::string& bytes, size_t word) {
  uint64_t w;
  std::memcpy(&w, bytes.data() + word * 8, 8);
  return w;
}
inline void set_word(std::string& bytes, size_t word, uint64_t w) { std::memcpy(bytes.data() + word * 8, &w, 8); }

// A root struct of one data word (`data`, e.g. a union's discriminant) and one pointer
// that points back at the struct itself: a cycle, infinitely deep if followed.
inline std::string pointer_cycle(uint64_t data) {
  std::string bytes(4 * 8, '\0');
  set_word(bytes, 0, uint64_t(3) << 32);           // one segment of 3 words
  set_word(bytes, 1, 0x0001000100000000ull);       // root: struct at +0, 1 data word, 1 pointer
  set_word(bytes, 2, data);
  set_word(bytes, 3, 0x00010001FFFFFFF8ull);       // pointer 0: struct at -2 (the root struct)
  return bytes;
}

// `frame` with its first list pointer of `element_size` (Cap'n Proto's code: 2 bytes, 4
// four-byte elements, 5 eight-byte ones) and `count` elements made to claim 2^29 - 1
// elements: far more than the message holds. Throws std::logic_error if there is none.
inline std::string claim_huge_list(std::string frame, unsigned element_size, uint32_t count) {
  for (size_t w = 1; w < frame.size() / 8; ++w) {
    const uint64_t p = word_at(frame, w);
    if ((p & 3) == 1 && ((p >> 32) & 7) == element_size && (p >> 35) == count) {
      set_word(frame, w, (p & 0x7FFFFFFFFull) | (uint64_t((1u << 29) - 1) << 35));
      return frame;
    }
  }
  throw std::logic_error("no list pointer of " + std::to_string(count) + " elements in the frame");
}

// `frame` with the root struct's first 16 data bits, where a union of pointer fields keeps
// its discriminant, set to `which`.
inline std::string with_discriminant(std::string frame, uint16_t which) {
  std::memcpy(frame.data() + 16, &which, 2);
  return frame;
}

}  // namespace polyak::test
