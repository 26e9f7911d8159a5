#include "common/tensorboard.h"

#include <unistd.h>

#include <cerrno>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <stdexcept>

#include "common/crc32c.h"
#include "common/protobuf_writer.h"

namespace polyak {

// TFRecord's checksum: CRC-32C, rotated right by 15 bits plus a constant (TensorFlow's
// reason: a CRC computed over data that itself holds CRCs is weak). As TensorFlow's
// tensorflow/core/lib/hash/crc32c.h defines Mask and kMaskDelta.
uint32_t masked_crc32c(const void* data, size_t n) {
  const uint32_t crc = crc32c(0, data, n);
  return ((crc >> 15) | (crc << 17)) + 0xa282ead8u;
}

namespace {

using protobuf::put_fixed32;
using protobuf::put_fixed64;

// Field numbers of tensorflow's event.proto (tensorflow/core/util/event.proto; the same
// in tensorboard/compat/proto/event.proto) and summary.proto
// (tensorflow/core/framework/summary.proto).
constexpr uint32_t kEventWallTime = 1;     // double
constexpr uint32_t kEventStep = 2;         // int64
constexpr uint32_t kEventFileVersion = 3;  // string
constexpr uint32_t kEventSummary = 5;      // Summary
constexpr uint32_t kSummaryValue = 1;      // repeated Summary.Value
constexpr uint32_t kValueTag = 1;          // string
constexpr uint32_t kValueSimpleValue = 2;  // float

// What TensorBoard expects as the first record of an events file ("All versions start
// with brain.Event:", event.proto).
constexpr std::string_view kFileVersion = "brain.Event:2";

// The wall time and step every Event starts with.
void put_event_head(protobuf::Writer& event, double wall_time, int64_t step) {
  event.float64(kEventWallTime, wall_time);
  event.varint(kEventStep, uint64_t(step));  // int64: a negative step takes ten bytes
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
  protobuf::Writer event(event_);
  put_event_head(event, wall_time, 0);
  event.bytes(kEventFileVersion, kFileVersion);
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
  event_.clear();  // keeps its capacity
  protobuf::Writer event(event_);
  put_event_head(event, wall_time, step);
  const size_t summary = event.begin_message(kEventSummary);
  const size_t summary_value = event.begin_message(kSummaryValue);
  event.bytes(kValueTag, tag);
  event.float32(kValueSimpleValue, value);
  event.end_message(summary_value);
  event.end_message(summary);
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
