// TensorBoard event files: the masked CRC and whole records against reference bytes made
// elsewhere, scalars decoded back bit for bit by an independent reader
// (tests/support/tfevents.h), every corrupted byte caught, file naming, bad input, and a
// scalar that allocates nothing.
#include "common/tensorboard.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <unistd.h>

#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <string>
#include <vector>

#include "common/crc32c.h"
#include "tests/support/allocation_counter.h"
#include "tests/support/files.h"
#include "tests/support/tfevents.h"

namespace polyak {
namespace {

namespace fs = std::filesystem;
using ::testing::HasSubstr;
using ::testing::StartsWith;

class TensorBoardTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() / ("polyak-tb-" + std::to_string(getpid()));
    fs::remove_all(dir_);
  }
  void TearDown() override { fs::remove_all(dir_); }
  fs::path dir_;
};

std::string from_hex(const std::string& hex) {
  std::string bytes;
  for (size_t i = 0; i + 1 < hex.size(); i += 2) bytes.push_back(char(std::stoi(hex.substr(i, 2), nullptr, 16)));
  return bytes;
}

uint32_t float_bits(float f) {
  uint32_t b;
  std::memcpy(&b, &f, 4);
  return b;
}

TEST(MaskedCrcTest, MatchesAKnownAnswer) {
  // Reference from a one-off python3 bitwise CRC-32C loop (polynomial 0x82F63B78, init and
  // final xor 0xFFFFFFFF): crc32c("123456789") = 0xE3069283, masked
  // ((c >> 15) | (c << 17)) + 0xa282ead8 mod 2^32 = 0xC78AB0E5.
  const std::string digits = "123456789";
  EXPECT_EQ(masked_crc32c(digits.data(), digits.size()), 0xC78AB0E5u);
  EXPECT_EQ(test::tf_masked_crc(digits, 0, digits.size()), 0xC78AB0E5u);  // the test's reader agrees
}

TEST_F(TensorBoardTest, FirstRecordIsTheFileVersionByteForByte) {
  { TensorBoardWriter writer(dir_.string(), 1700000000.25); }
  const auto files = test::tf_event_files(dir_);
  ASSERT_EQ(files.size(), 1u);
  // Reference bytes encoded by hand in a one-off python3 script (struct.pack, the bitwise
  // CRC above): Event{wall_time: 1700000000.25, step: 0, file_version: "brain.Event:2"}
  // framed as a TFRecord.
  EXPECT_EQ(test::slurp(files[0]),
            from_hex("1a00000000000000129bd82d"                                        // length 26, its CRC
                     "0900001040fc54d941" "1000" "1a0d627261696e2e4576656e743a32"     // wall time, step, version
                     "52ef9793"));                                                    // data CRC
}

TEST_F(TensorBoardTest, ScalarRecordByteForByte) {
  std::string path;
  {
    TensorBoardWriter writer(dir_.string(), 1700000000.25);
    writer.scalar("eval/return_mean", 2000, -123.25f, 1700000000.5);
    path = writer.path();
  }
  // Same python3 script: Event{wall_time: 1700000000.5, step: 2000, summary: Summary{value:
  // [Value{tag: "eval/return_mean", simple_value: -123.25}]}} framed as a TFRecord.
  const std::string reference = from_hex(
      "2700000000000000bbe1b146"                                   // length 39, its CRC
      "0900002040fc54d941" "10d00f"                                // wall time, step 2000
      "2a19" "0a17" "0a10" "6576616c2f72657475726e5f6d65616e"      // summary, value, tag
      "150080f6c2"                                                 // simple_value -123.25f
      "6eb8f9d0");                                                 // data CRC
  const std::string file = test::slurp(path);
  ASSERT_EQ(file.size(), 42u + reference.size());  // after the 42-byte version record
  EXPECT_EQ(file.substr(42), reference);
}

TEST_F(TensorBoardTest, ScalarsDecodeBackExactly) {
  struct Point {
    std::string tag;
    int64_t step;
    float value;
    double wall_time;
  };
  const std::vector<Point> points = {
      {"eval/return_mean", 0, -1234.5f, 1700000001.0},
      {"train/critic_loss", 1, 0.1f, 1700000001.125},                        // not a short binary fraction
      {"perf/updates_per_s", 300, std::numeric_limits<float>::denorm_min(), 1700000002.0},
      {"x", int64_t{1} << 40, -0.0f, 1700000003.0},                           // multi-byte step varint
      {std::string(200, 't'), 7, 3.0e38f, 1.5},                               // a tag length of 2 varint bytes
      {"replay/size", -5, std::numeric_limits<float>::quiet_NaN(), 1700000004.0},  // negative step: 10 bytes
      {"policy/version", 9, std::numeric_limits<float>::infinity(), 1700000005.0},
  };
  std::string path;
  {
    TensorBoardWriter writer(dir_.string(), 1700000000.0);
    for (const Point& p : points) writer.scalar(p.tag, p.step, p.value, p.wall_time);
    writer.flush();
    path = writer.path();
    // Flushed: a reader sees every record while the writer is still open.
    EXPECT_EQ(test::read_tf_events(path).size(), points.size() + 1);
  }
  const auto events = test::read_tf_events(path);
  ASSERT_EQ(events.size(), points.size() + 1);
  EXPECT_EQ(events[0].file_version, "brain.Event:2");
  EXPECT_EQ(events[0].wall_time, 1700000000.0);
  EXPECT_FALSE(events[0].has_summary);
  for (size_t i = 0; i < points.size(); ++i) {
    SCOPED_TRACE("point " + std::to_string(i));
    const test::TfEvent& e = events[i + 1];
    EXPECT_EQ(e.file_version, "");
    ASSERT_TRUE(e.has_summary);
    EXPECT_EQ(e.values, 1);
    EXPECT_EQ(e.tag, points[i].tag);
    EXPECT_EQ(e.step, points[i].step);
    EXPECT_EQ(float_bits(e.simple_value), float_bits(points[i].value));  // bit-exact, NaN and -0 too
    EXPECT_EQ(e.wall_time, points[i].wall_time);
  }
}

TEST_F(TensorBoardTest, AFileOfAwkwardScalarsIsByteForByteTheOneOfTheHandEncoder) {
  // Size and CRC-32C of this file as the hand encoder in tensorboard.cpp made it (commit
  // c167ef4, before common/protobuf_writer): multi-byte and negative steps, a two-byte tag
  // length, NaN, -0 and infinity. The shared writer must not change a byte.
  std::string path;
  {
    TensorBoardWriter writer(dir_.string(), 1700000000.0);
    writer.scalar("x", int64_t{1} << 40, -0.0f, 1700000003.0);
    writer.scalar(std::string(200, 't'), 7, 3.0e38f, 1.5);
    writer.scalar("replay/size", -5, std::numeric_limits<float>::quiet_NaN(), 1700000004.0);
    writer.scalar("policy/version", 9, std::numeric_limits<float>::infinity(), 1700000005.0);
    path = writer.path();
  }
  const std::string file = test::slurp(path);
  EXPECT_EQ(file.size(), 437u);
  EXPECT_EQ(crc32c(0, file.data(), file.size()), 0x609d11fau);
}

TEST_F(TensorBoardTest, EveryCorruptedByteIsCaughtByTheCrcs) {
  std::string path;
  {
    TensorBoardWriter writer(dir_.string(), 1700000000.0);
    writer.scalar("train/actor_loss", 12, -3.5f, 1700000000.5);
    writer.scalar("train/q_mean", 13, 4.25f, 1700000000.75);
    path = writer.path();
  }
  const std::string good = test::slurp(path);
  ASSERT_EQ(test::read_tf_records(good).size(), 3u);  // intact, it reads
  for (size_t i = 0; i < good.size(); ++i) {
    std::string bad = good;
    bad[i] = char(bad[i] ^ 0x04);  // one bit of one byte
    EXPECT_THROW(test::read_tf_records(bad), std::runtime_error) << "byte " << i << " of " << good.size();
  }
  std::string cut = good.substr(0, good.size() - 1);  // a torn last record
  EXPECT_THROW(test::read_tf_records(cut), std::runtime_error);
}

TEST_F(TensorBoardTest, FileIsNamedAfterTheTimeAndHostAndNeverOverwritten) {
  char host[256] = {};
  ASSERT_EQ(gethostname(host, sizeof host - 1), 0);
  const std::string name = "events.out.tfevents.1700000000." + std::string(host);
  std::string first, second;
  {
    TensorBoardWriter a(dir_.string(), 1700000000.75);  // the name keeps whole seconds
    a.scalar("episode/return", 1, 1.0f, 1700000000.75);
    first = a.path();
  }
  {
    TensorBoardWriter b(dir_.string(), 1700000000.0);  // the same second: a new file beside it
    second = b.path();
  }
  EXPECT_EQ(fs::path(first).filename(), name);
  EXPECT_EQ(fs::path(second).filename(), name + ".1");
  EXPECT_EQ(test::read_tf_events(first).size(), 2u);  // untouched
  EXPECT_EQ(test::read_tf_events(second).size(), 1u);
  const auto files = test::tf_event_files(dir_);
  ASSERT_EQ(files.size(), 2u);
  EXPECT_EQ(files[0], fs::path(first));  // name order is creation order
}

TEST_F(TensorBoardTest, RefusesAnEmptyTagAndNonFiniteWallTimes) {
  const double nan = std::numeric_limits<double>::quiet_NaN(), inf = std::numeric_limits<double>::infinity();
  EXPECT_THROW(TensorBoardWriter(dir_.string(), nan), std::invalid_argument);
  EXPECT_THROW(TensorBoardWriter(dir_.string(), -1.0), std::invalid_argument);
  TensorBoardWriter writer(dir_.string(), 1700000000.0);
  try {
    writer.scalar("", 3, 1.0f, 1700000000.0);
    ADD_FAILURE() << "an empty tag was accepted";
  } catch (const std::invalid_argument& e) {
    EXPECT_THAT(e.what(), HasSubstr("empty tag"));
  }
  try {
    writer.scalar("eval/return_mean", 3, 1.0f, inf);
    ADD_FAILURE() << "an infinite wall time was accepted";
  } catch (const std::invalid_argument& e) {
    EXPECT_THAT(e.what(), HasSubstr("wall time inf is not finite"));
  }
  writer.flush();
  EXPECT_EQ(test::read_tf_events(writer.path()).size(), 1u);  // nothing refused was written
}

TEST_F(TensorBoardTest, AnUncreatableDirectoryIsAnErrorNamingThePath) {
  fs::create_directories(dir_);
  std::ofstream(dir_ / "file") << "not a directory";
  const std::string tb = (dir_ / "file" / "tb").string();
  try {
    TensorBoardWriter writer(tb, 1700000000.0);
    ADD_FAILURE() << "created an events file under a regular file";
  } catch (const std::runtime_error& e) {
    EXPECT_THAT(e.what(), HasSubstr(tb));
  }
}

TEST_F(TensorBoardTest, AScalarAllocatesNothing) {
  TensorBoardWriter writer(dir_.string(), 1700000000.0);
  writer.scalar("train/critic_loss", 0, 1.0f, 1700000000.0);  // grows the reused buffers
  AllocationCounter counter;
  for (int i = 1; i <= 1000; ++i) writer.scalar("train/critic_loss", i, float(i), 1700000000.0 + i);
  writer.flush();
  EXPECT_EQ(counter.count(), 0);
}

}  // namespace
}  // namespace polyak
