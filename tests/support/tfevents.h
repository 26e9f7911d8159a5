// A reader of TensorBoard event files for tests, written apart from common/tensorboard.cpp
// (its own bitwise CRC-32C, its own protobuf parsing) so that the two can be held to each
// other: a file only decodes here if both agree on the TFRecord framing, the masked CRCs
// and the Event / Summary field numbers.
#pragma once

#include <algorithm>
#include <cstdint>
#include <cstring>
#include <filesystem>
#include <stdexcept>
#include <string>
#include <vector>

#include "tests/support/files.h"

namespace polyak::test {

// CRC-32C one bit at a time (reflected Castagnoli polynomial 0x82F63B78), masked as
// TFRecord does.
inline uint32_t tf_masked_crc(const std::string& bytes, size_t from, size_t n) {
  uint32_t crc = 0xFFFFFFFFu;
  for (size_t i = from; i < from + n; ++i) {
    crc ^= uint8_t(bytes[i]);
    for (int bit = 0; bit < 8; ++bit) crc = (crc & 1) ? (crc >> 1) ^ 0x82F63B78u : crc >> 1;
  }
  crc ^= 0xFFFFFFFFu;
  return ((crc >> 15) | (crc << 17)) + 0xa282ead8u;
}

inline uint64_t little_endian(const std::string& bytes, size_t at, int n) {
  uint64_t v = 0;
  for (int i = 0; i < n; ++i) v |= uint64_t(uint8_t(bytes.at(at + size_t(i)))) << (8 * i);
  return v;
}

// The records of a TFRecord stream. Throws std::runtime_error at the first record that is
// cut short or whose length or data CRC does not match.
inline std::vector<std::string> read_tf_records(const std::string& bytes) {
  std::vector<std::string> records;
  for (size_t at = 0; at < bytes.size();) {
    const std::string where = "record " + std::to_string(records.size()) + " at byte " + std::to_string(at);
    if (bytes.size() - at < 12) throw std::runtime_error(where + ": header cut short");
    const uint64_t length = little_endian(bytes, at, 8);
    if (uint32_t(little_endian(bytes, at + 8, 4)) != tf_masked_crc(bytes, at, 8)) {
      throw std::runtime_error(where + ": length CRC mismatch");
    }
    if (bytes.size() - at - 12 < length + 4) throw std::runtime_error(where + ": data cut short");
    if (uint32_t(little_endian(bytes, at + 12 + length, 4)) != tf_masked_crc(bytes, at + 12, length)) {
      throw std::runtime_error(where + ": data CRC mismatch");
    }
    records.push_back(bytes.substr(at + 12, length));
    at += 12 + length + 4;
  }
  return records;
}

// The fields of an Event this project writes (tensorflow/core/util/event.proto and
// tensorflow/core/framework/summary.proto).
struct TfEvent {
  double wall_time = 0;       // field 1, double
  int64_t step = 0;           // field 2, int64
  std::string file_version;   // field 3, string
  bool has_summary = false;   // field 5, Summary
  std::string tag;            // Summary.value (1) -> Value.tag (1); the last value's
  float simple_value = 0;     // Value.simple_value (2), float
  int values = 0;             // how many Summary.value entries
};

// Protobuf fields of one message: calls `field(number, wire_type, begin, end)` with the
// value's bytes [begin, end) (a varint's, a fixed's, or a length-delimited payload's).
template <class Field>
void for_each_field(const std::string& m, size_t begin, size_t end, Field field) {
  auto varint = [&](size_t& at) {
    uint64_t v = 0;
    for (int shift = 0;; shift += 7) {
      if (at >= end || shift > 63) throw std::runtime_error("bad varint at byte " + std::to_string(at));
      const uint8_t b = uint8_t(m[at++]);
      v |= uint64_t(b & 0x7f) << shift;
      if (!(b & 0x80)) return v;
    }
  };
  for (size_t at = begin; at < end;) {
    const uint64_t key = varint(at);
    const int number = int(key >> 3), wire_type = int(key & 7);
    size_t from = at;
    switch (wire_type) {
      case 0: varint(at); break;
      case 1: at += 8; break;
      case 2: { const uint64_t n = varint(at); from = at; at += n; break; }
      case 5: at += 4; break;
      default: throw std::runtime_error("unexpected wire type " + std::to_string(wire_type));
    }
    if (at > end) throw std::runtime_error("field " + std::to_string(number) + " runs past its message");
    field(number, wire_type, from, at);
  }
}

inline TfEvent parse_tf_event(const std::string& m) {
  TfEvent e;
  auto expect = [](int number, int wire_type, int wanted) {
    if (wire_type != wanted) {
      throw std::runtime_error("field " + std::to_string(number) + " has wire type " + std::to_string(wire_type));
    }
  };
  for_each_field(m, 0, m.size(), [&](int number, int wire_type, size_t b, size_t end) {
    if (number == 1) {
      expect(number, wire_type, 1);
      const uint64_t bits = little_endian(m, b, 8);
      std::memcpy(&e.wall_time, &bits, 8);
    } else if (number == 2) {
      expect(number, wire_type, 0);
      uint64_t v = 0;
      for (int shift = 0; b < end; shift += 7) v |= uint64_t(uint8_t(m[b++]) & 0x7f) << shift;
      e.step = int64_t(v);
    } else if (number == 3) {
      expect(number, wire_type, 2);
      e.file_version = m.substr(b, end - b);
    } else if (number == 5) {
      expect(number, wire_type, 2);
      e.has_summary = true;
      for_each_field(m, b, end, [&](int sn, int sw, size_t vb, size_t ve) {
        if (sn != 1) return;  // Summary.value
        expect(sn, sw, 2);
        ++e.values;
        for_each_field(m, vb, ve, [&](int vn, int vw, size_t fb, size_t fe) {
          if (vn == 1) {
            expect(vn, vw, 2);
            e.tag = m.substr(fb, fe - fb);
          } else if (vn == 2) {
            expect(vn, vw, 5);
            const uint32_t bits = uint32_t(little_endian(m, fb, 4));
            std::memcpy(&e.simple_value, &bits, 4);
          }
        });
      });
    }
  });
  return e;
}

// Every Event of one events file, in order.
inline std::vector<TfEvent> read_tf_events(const std::filesystem::path& path) {
  std::vector<TfEvent> events;
  for (const std::string& r : read_tf_records(slurp(path))) events.push_back(parse_tf_event(r));
  return events;
}

// The events files of a directory (names containing "tfevents"), in name order, as
// TensorBoard reads them.
inline std::vector<std::filesystem::path> tf_event_files(const std::filesystem::path& dir) {
  std::vector<std::filesystem::path> files;
  if (!std::filesystem::is_directory(dir)) return files;
  for (const auto& entry : std::filesystem::directory_iterator(dir)) {
    if (entry.path().filename().string().find("tfevents") != std::string::npos) files.push_back(entry.path());
  }
  std::sort(files.begin(), files.end());
  return files;
}

}  // namespace polyak::test
