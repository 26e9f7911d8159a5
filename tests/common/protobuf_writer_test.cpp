// The protobuf wire writer against encodings computed by hand: the examples of Google's
// encoding guide (protobuf.dev/programming-guides/encoding), the varint boundaries, the
// fixed-width and float fields, and submessages written in place byte-identical to the
// same submessage encoded apart, short and long.
#include "common/protobuf_writer.h"

#include <gtest/gtest.h>

#include <cstdint>
#include <limits>
#include <string>

#include "tests/support/allocation_counter.h"

namespace polyak::protobuf {
namespace {

// "ac 02" -> the bytes 0xac 0x02.
std::string bytes_of(std::initializer_list<int> values) {
  std::string out;
  for (int v : values) out.push_back(char(v));
  return out;
}

std::string varint_of(uint64_t v) {
  std::string out;
  put_varint(out, v);
  return out;
}

TEST(ProtobufWriterTest, VarintsAreSevenBitsAByteLowBitsFirst) {
  EXPECT_EQ(varint_of(0), bytes_of({0x00}));
  EXPECT_EQ(varint_of(1), bytes_of({0x01}));
  EXPECT_EQ(varint_of(127), bytes_of({0x7f}));             // the largest one-byte varint
  EXPECT_EQ(varint_of(128), bytes_of({0x80, 0x01}));       // the smallest two-byte one
  EXPECT_EQ(varint_of(150), bytes_of({0x96, 0x01}));       // the guide's 150
  EXPECT_EQ(varint_of(300), bytes_of({0xac, 0x02}));       // the guide's 300
  EXPECT_EQ(varint_of(16384), bytes_of({0x80, 0x80, 0x01}));
  // int64 -1: two's complement, ten bytes, as the guide says of negative int32/int64
  EXPECT_EQ(varint_of(uint64_t(int64_t{-1})),
            bytes_of({0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0x01}));
}

TEST(ProtobufWriterTest, VarintSizeCountsTheBytesPutVarintWrites) {
  for (uint64_t v : {uint64_t{0}, uint64_t{127}, uint64_t{128}, uint64_t{300}, uint64_t{1} << 35,
                     std::numeric_limits<uint64_t>::max()}) {
    EXPECT_EQ(varint_size(v), varint_of(v).size()) << v;
  }
  EXPECT_EQ(varint_size(std::numeric_limits<uint64_t>::max()), 10u);
}

TEST(ProtobufWriterTest, AVarintFieldIsItsKeyThenItsValue) {
  std::string out;
  Writer(out).varint(1, 150);
  EXPECT_EQ(out, bytes_of({0x08, 0x96, 0x01}));  // the guide's Test1 {a: 150}
}

TEST(ProtobufWriterTest, AStringFieldIsItsKeyItsLengthAndItsBytes) {
  std::string out;
  Writer(out).bytes(2, "testing");
  EXPECT_EQ(out, bytes_of({0x12, 0x07}) + "testing");  // the guide's Test2 {b: "testing"}
}

TEST(ProtobufWriterTest, FieldNumbersFromSixteenTakeATwoByteKey) {
  std::string out;
  Writer(out).varint(15, 1).varint(16, 1).varint(20, 2);
  EXPECT_EQ(out, bytes_of({0x78, 0x01,          // 15 << 3 | 0 = 120: one byte
                           0x80, 0x01, 0x01,    // 16 << 3 | 0 = 128: two bytes
                           0xa0, 0x01, 0x02})); // 20 << 3 | 0 = 160
}

TEST(ProtobufWriterTest, FixedWidthFieldsAreLittleEndian) {
  std::string out;
  Writer(out).fixed32(1, 0x01020304u).fixed64(2, 0x0102030405060708u);
  EXPECT_EQ(out, bytes_of({0x0d, 0x04, 0x03, 0x02, 0x01,                            // 1 << 3 | 5
                           0x11, 0x08, 0x07, 0x06, 0x05, 0x04, 0x03, 0x02, 0x01}));  // 2 << 3 | 1
}

TEST(ProtobufWriterTest, FloatsAreTheirIeeeBitsAsFixedWidth) {
  std::string out;
  Writer(out).float32(2, -123.25f).float64(1, 1.0);
  // -123.25f = 0xc2f68000; 1.0 = 0x3ff0000000000000
  EXPECT_EQ(out, bytes_of({0x15, 0x00, 0x80, 0xf6, 0xc2,
                           0x09, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0xf0, 0x3f}));
}

TEST(ProtobufWriterTest, ASubmessageInPlaceIsTheGuidesEmbeddedMessage) {
  std::string out;
  Writer writer(out);
  const size_t c = writer.begin_message(3);
  writer.varint(1, 150);
  writer.end_message(c);
  EXPECT_EQ(out, bytes_of({0x1a, 0x03, 0x08, 0x96, 0x01}));  // the guide's Test3 {c: {a: 150}}
}

TEST(ProtobufWriterTest, NestedSubmessagesInPlaceEqualTheSameEncodedApart) {
  // Bodies of 127, 128 and 300 bytes: the length takes one, two and two bytes; the outer
  // message then grows past 128 too.
  for (size_t tag_length : {size_t{0}, size_t{125}, size_t{126}, size_t{298}}) {
    SCOPED_TRACE("tag of " + std::to_string(tag_length) + " bytes");
    const std::string tag(tag_length, 't');
    std::string in_place;
    Writer writer(in_place);
    writer.varint(2, 7);
    const size_t outer = writer.begin_message(5);
    const size_t inner = writer.begin_message(1);
    writer.bytes(1, tag);
    writer.end_message(inner);
    writer.end_message(outer);
    writer.varint(3, 1);

    std::string value, summary, apart;
    Writer(value).bytes(1, tag);
    Writer(summary).bytes(1, value);
    Writer(apart).varint(2, 7).bytes(5, summary).varint(3, 1);
    EXPECT_EQ(in_place, apart);
  }
}

TEST(ProtobufWriterTest, ReusingTheStringAllocatesNothing) {
  std::string out;
  const std::string tag(300, 't');  // lengths of two bytes: the body moves up
  const auto encode = [&] {
    out.clear();
    Writer writer(out);
    const size_t m = writer.begin_message(5);
    writer.bytes(1, tag).float32(2, 1.0f);
    writer.end_message(m);
  };
  encode();  // grows the string
  AllocationCounter counter;
  for (int i = 0; i < 100; ++i) encode();
  EXPECT_EQ(counter.count(), 0);
}

}  // namespace
}  // namespace polyak::protobuf
