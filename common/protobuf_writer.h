// The protocol buffer wire format, written by hand for the two files Polyak makes for
// other programs: TensorBoard event files (common/tensorboard.cpp: tensorflow's Event and
// Summary) and the ONNX export (learner/onnx_export.cpp: ModelProto). Neither needs more
// than varints, fixed-width numbers and length-delimited fields, so Polyak depends on no
// protobuf library; the users keep the field numbers of their .proto files.
//
// Encoding (protobuf.dev/programming-guides/encoding): a field is a varint key (field
// number << 3 | wire type) followed by its value: wire type 0 a varint (7 bits a byte, low
// bits first, the high bit set on every byte but the last), 1 eight little-endian bytes,
// 2 a varint length and that many bytes, 5 four little-endian bytes. Integers are written
// as varints of their two's complement (int32/int64 semantics: a negative value takes ten
// bytes); no zigzag (sint) and no packed repeated fields, which no user needs yet.
#pragma once

#include <cstddef>
#include <cstdint>
#include <string>
#include <string_view>

namespace polyak::protobuf {

enum class WireType : uint32_t { kVarint = 0, kFixed64 = 1, kLengthDelimited = 2, kFixed32 = 5 };

// Bytes the varint of `v` takes: 1 to 10.
size_t varint_size(uint64_t v);

// The wire's primitives, appended to `out` with no key: also what TFRecord framing (a
// little-endian length and CRCs) is made of.
void put_varint(std::string& out, uint64_t v);
void put_fixed32(std::string& out, uint32_t v);
void put_fixed64(std::string& out, uint64_t v);

// Appends fields to a string the caller owns. Writes only ever grow the string, so a
// caller that clears and reuses it allocates nothing once its capacity has reached the
// longest message. Field numbers must be in 1 .. 2^29 - 1 (not checked: they are
// constants of the caller's schema). Not thread-safe; holds a reference to `out`.
class Writer {
 public:
  explicit Writer(std::string& out) : out_(out) {}

  Writer& varint(uint32_t field, uint64_t value);  // uint*, int* (as uint64_t), bool, enum
  Writer& fixed32(uint32_t field, uint32_t value);
  Writer& fixed64(uint32_t field, uint64_t value);
  Writer& float32(uint32_t field, float value);   // `float`: its IEEE bits as fixed32
  Writer& float64(uint32_t field, double value);  // `double`: its IEEE bits as fixed64
  // `string`, `bytes`, or a submessage encoded into a string of its own.
  Writer& bytes(uint32_t field, std::string_view value);

  // A submessage written in place, between begin_message and end_message(mark) (nesting
  // allowed, closed inside out). begin_message writes the key and a one-byte length;
  // end_message writes the body's real length there, moving the body up when its length
  // needs more than one byte (bodies of 128 bytes or more). The bytes are those of bytes()
  // with the submessage encoded apart.
  size_t begin_message(uint32_t field);
  void end_message(size_t mark);

 private:
  void key(uint32_t field, WireType type) { put_varint(out_, uint64_t(field) << 3 | uint64_t(type)); }

  std::string& out_;
};

}  // namespace polyak::protobuf
