// TensorBoard event files: scalar curves a live `tensorboard --logdir runs` can plot.
//
// A TensorBoardWriter owns one file DIR/events.out.tfevents.<unix seconds>.<hostname>,
// a sequence of TFRecord records each holding one tensorflow `Event` protobuf. The first
// record says the file's version ("brain.Event:2"); each scalar() appends one Event
// with a Summary of one simple_value. Both encodings are written by hand (no protobuf
// dependency): the Event with common/protobuf_writer.h, the TFRecord framing here; see
// tensorboard.cpp for the field numbers and their source.
//
// Writes go through a stdio buffer: a reader sees them after flush() (or when the buffer
// fills). A writer that is dropped closes its file; a crash loses at most what was not
// flushed, and a torn last record is skipped by TensorBoard (its CRC does not match).
#pragma once

#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <string>
#include <string_view>

namespace polyak {

// TFRecord's checksum of `n` bytes: CRC-32C, masked (see tensorboard.cpp). Exposed so a
// test can hold it to a known answer.
uint32_t masked_crc32c(const void* data, size_t n);

class TensorBoardWriter {
 public:
  // Creates `dir` (and its parents) if needed and a new events file in it, named after
  // `wall_time` (Unix seconds) and this host, and writes the file_version record with
  // that wall time. Never overwrites: if a file of that name exists (a second writer in
  // the same second, as on a quick resume), ".1", ".2", ... is appended to the name, so
  // TensorBoard, which reads every events file of a directory in name order, reads the
  // older file first. Throws std::invalid_argument for a non-finite or negative
  // `wall_time`, std::runtime_error naming the path if the file cannot be created or
  // written.
  TensorBoardWriter(const std::string& dir, double wall_time);
  ~TensorBoardWriter();
  TensorBoardWriter(const TensorBoardWriter&) = delete;
  TensorBoardWriter& operator=(const TensorBoardWriter&) = delete;

  // Appends the point (step, value) of the curve `tag`, logged at `wall_time` (Unix
  // seconds). A NaN or infinite value is written as it is (TensorBoard shows it; a loss
  // that diverged should be seen). Allocates nothing once the record buffer has grown to
  // the longest tag's record. Throws std::invalid_argument for an empty tag or a
  // non-finite wall time, std::runtime_error naming the path if the write fails.
  void scalar(std::string_view tag, int64_t step, float value, double wall_time);

  // Hands everything written so far to the operating system, so a reader sees it.
  // Throws std::runtime_error naming the path on failure.
  void flush();

  // The events file's path.
  const std::string& path() const { return path_; }

 private:
  // Frames `event_` (an encoded Event) as a TFRecord into `record_` and writes it.
  void write_record();

  std::string path_;
  std::FILE* file_ = nullptr;
  std::string event_;   // the Event being encoded, reused
  std::string record_;  // the framed record, reused
};

}  // namespace polyak
