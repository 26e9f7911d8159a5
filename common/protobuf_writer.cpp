#include "common/protobuf_writer.h"

#include <bit>

namespace polyak::protobuf {

size_t varint_size(uint64_t v) {
  size_t n = 1;
  for (; v >= 0x80; v >>= 7) ++n;
  return n;
}

void put_varint(std::string& out, uint64_t v) {
  for (; v >= 0x80; v >>= 7) out.push_back(char(uint8_t(v) | 0x80));
  out.push_back(char(v));
}

// Little-endian by shifts, whatever the machine's byte order.
void put_fixed32(std::string& out, uint32_t v) {
  for (int i = 0; i < 4; ++i) out.push_back(char(v >> (8 * i)));
}

void put_fixed64(std::string& out, uint64_t v) {
  for (int i = 0; i < 8; ++i) out.push_back(char(v >> (8 * i)));
}

Writer& Writer::varint(uint32_t field, uint64_t value) {
  key(field, WireType::kVarint);
  put_varint(out_, value);
  return *this;
}

Writer& Writer::fixed32(uint32_t field, uint32_t value) {
  key(field, WireType::kFixed32);
  put_fixed32(out_, value);
  return *this;
}

Writer& Writer::fixed64(uint32_t field, uint64_t value) {
  key(field, WireType::kFixed64);
  put_fixed64(out_, value);
  return *this;
}

Writer& Writer::float32(uint32_t field, float value) { return fixed32(field, std::bit_cast<uint32_t>(value)); }

Writer& Writer::float64(uint32_t field, double value) { return fixed64(field, std::bit_cast<uint64_t>(value)); }

Writer& Writer::bytes(uint32_t field, std::string_view value) {
  key(field, WireType::kLengthDelimited);
  put_varint(out_, value.size());
  out_.append(value);
  return *this;
}

size_t Writer::begin_message(uint32_t field) {
  key(field, WireType::kLengthDelimited);
  out_.push_back('\0');  // the length, one byte until end_message knows better
  return out_.size();    // where the body starts
}

void Writer::end_message(size_t mark) {
  const size_t length = out_.size() - mark;
  const size_t width = varint_size(length);
  // Within the capacity reserved by earlier, longer messages, insert moves and allocates
  // nothing.
  if (width > 1) out_.insert(mark, width - 1, '\0');
  char* at = out_.data() + mark - 1;
  uint64_t v = length;
  for (; v >= 0x80; v >>= 7) *at++ = char(uint8_t(v) | 0x80);
  *at = char(v);
}

}  // namespace polyak::protobuf
