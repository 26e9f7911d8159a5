#include "common/tensorboard.h"

#include <unistd.h>

#include <cerrno>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <stdexcept>

#include "common/crc32c.h"

namespace polyak {

// TFRecord's checksum: CRC-32C, rotated right by 15 bits plus a constant (TensorFlow's
// reason: a CRC computed over data that itself holds CRCs is weak). As TensorFlow's
// tensorflow/core/lib/hash/crc32c.h defines Mask and kMaskDelta.
uint32_t masked_crc32c(const void* data, size_t n) {
  const uint32_t crc = crc32c(0, data, n);
  return ((crc >> 15) | (crc << 17)) + 0xa282ead8u;
}

namespace {

// Protocol buffer wire format (protobuf.dev/programming-guides/encoding): a field is a
// varint key (field number << 3 | wire type) followed by its value; wire type 0 a varint,
// 1 eight little-endian bytes, 2 a varint length and that many bytes, 5 four
// little-endian bytes.
constexpr char key(int field, int wire_type) { return char(field << 3 | wire_type); }

size_t varint_size(uint64_t v) {
  size_t n = 1;
  for (; v >= 0x80; v >>= 7) ++n;
  return n;
}

void put_varint(std::string& out, uint64_t v) {
  for (; v >= 0x80; v >>= 7) out.push_back(char(uint8_t(v) | 0x80));
  out.push_back(char(v));
}

void put_fixed32(std::string& out, uint32_t v) {
  for (int i = 0; i < 4; ++i) out.push_back(char(v >> (8 * i)));
}

void put_fixed64(std::string& out, uint64_t v) {
  for (int i = 0; i < 8; ++i) out.push_back(char(v >> (8 * i)));
}

// Field numbers of tensorflow's event.proto (tensorflow/core/util/event.proto; the same
// in tensorboard/compat/proto/event.proto) and summary.proto
// (tensorflow/core/framework/summary.proto).
constexpr int kEventWallTime = 1;     // double
constexpr int kEventStep = 2;         // int64
constexpr int kEventFileVersion = 3;  // string
constexpr int kEventSummary = 5;      // Summary
constexpr int kSummaryValue = 1;      // repeated Summary.Value
constexpr int kValueTag = 1;          // string
constexpr int kValueSimpleValue = 2;  // float

// What TensorBoard expects as the first record of an events file ("All versions start
// with brain.Event:", event.proto).
constexpr std::string_view kFileVersion = "brain.Event:2";

// The wall time and step every Event starts with.
void put_event_head(std::string& event, double wall_time, int64_t step) {
  uint64_t bits;
  std::memcpy(&bits, &wall_time, sizeof bits);
  event.push_back(key(kEventWallTime, 1));
  put_fixed64(event, bits);
  event.push_back(key(kEventStep, 0));
  put_varint(event, uint64_t(step));  // int64: a negative step takes ten bytes
}

void require_finite_wall_time(double wall_time) {
  if (!std::isfinite(wall_time)) {
    throw std::invalid_argument("tensorboard: wall time " + std::to_string(wall_time) + " is not finite");
  }
}

std::string hostname() {
  char name[256] = {};
  if (gethostname(name, sizeof name - 1) != 0 || name[0] == '\0') return "localhost";
  return name;
}

}  // namespace

TensorBoardWriter::TensorBoardWriter(const std::string& dir, double wall_time) {
  require_finite_wall_time(wall_time);
  if (wall_time < 0) {
    throw std::invalid_argument("tensorboard: wall time " + std::to_string(wall_time) + " is before 1970");
  }
  std::filesystem::create_directories(dir);  // throws filesystem_error naming dir
  const std::string base = dir + "/events.out.tfevents." + std::to_string(int64_t(wall_time)) + "." + hostname();
  // "x": fail rather than truncate if the file exists.
  for (int suffix = 0; !file_; ++suffix) {
    path_ = suffix == 0 ? base : base + "." + std::to_string(suffix);
    file_ = std::fopen(path_.c_str(), "wbx");
    if (!file_ && (errno != EEXIST || suffix == 1000)) {
      throw std::runtime_error("cannot create " + path_ + ": " + std::strerror(errno));
    }
  }
  put_event_head(event_, wall_time, 0);
  event_.push_back(key(kEventFileVersion, 2));
  put_varint(event_, kFileVersion.size());
  event_.append(kFileVersion);
  try {
    write_record();
  } catch (...) {
    std::fclose(file_);  // the destructor does not run for a constructor that throws
    throw;
  }
}

TensorBoardWriter::~TensorBoardWriter() { std::fclose(file_); }

void TensorBoardWriter::scalar(std::string_view tag, int64_t step, float value, double wall_time) {
  if (tag.empty()) throw std::invalid_argument("tensorboard: empty tag for the scalar at step " + std::to_string(step));
  require_finite_wall_time(wall_time);
  // Nested messages are length-prefixed: sizes first, inside out.
  const size_t value_size = 1 + varint_size(tag.size()) + tag.size() + 1 + 4;
  const size_t summary_size = 1 + varint_size(value_size) + value_size;
  uint32_t value_bits;
  std::memcpy(&value_bits, &value, sizeof value_bits);

  event_.clear();  // keeps its capacity
  put_event_head(event_, wall_time, step);
  event_.push_back(key(kEventSummary, 2));
  put_varint(event_, summary_size);
  event_.push_back(key(kSummaryValue, 2));
  put_varint(event_, value_size);
  event_.push_back(key(kValueTag, 2));
  put_varint(event_, tag.size());
  event_.append(tag);
  event_.push_back(key(kValueSimpleValue, 5));
  put_fixed32(event_, value_bits);
  write_record();
}

void TensorBoardWriter::write_record() {
  // TFRecord: uint64 length, uint32 masked CRC of the length's 8 bytes, the data, uint32
  // masked CRC of the data; all little-endian.
  record_.clear();
  put_fixed64(record_, event_.size());
  put_fixed32(record_, masked_crc32c(record_.data(), 8));
  record_.append(event_);
  put_fixed32(record_, masked_crc32c(event_.data(), event_.size()));
  if (std::fwrite(record_.data(), 1, record_.size(), file_) != record_.size()) {
    throw std::runtime_error("cannot write " + path_ + ": " + std::strerror(errno));
  }
}

void TensorBoardWriter::flush() {
  if (std::fflush(file_) != 0) throw std::runtime_error("cannot write " + path_ + ": " + std::strerror(errno));
}

}  // namespace polyak
