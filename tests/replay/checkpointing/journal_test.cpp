// The shard's durability layer: the journal (group commit, segments), snapshots written by
// a forked child with the MANIFEST last, and recovery (torn tails cut, corruption refused).
#include "replay/checkpointing/journal.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <set>
#include <stdexcept>
#include <string>
#include <thread>
#include <utility>
#include <vector>

namespace polyak::replay {
namespace {

namespace fs = std::filesystem;
using ::testing::ElementsAre;
using ::testing::HasSubstr;
using Record = std::pair<uint32_t, std::string>;

// A fresh directory under /tmp per test, removed afterwards.
class TempDir {
 public:
  TempDir() {
    char name[] = "/tmp/polyak-durability-XXXXXX";
    if (!::mkdtemp(name)) throw std::runtime_error("mkdtemp failed");
    path_ = name;
  }
  ~TempDir() { fs::remove_all(path_); }
  const std::string& path() const { return path_; }
  std::string file(const std::string& name) const { return path_ + "/" + name; }

 private:
  std::string path_;
};

std::span<const std::byte> bytes(const std::string& s) { return std::as_bytes(std::span(s.data(), s.size())); }

std::string segment_file(uint64_t n) {
  char name[64];
  std::snprintf(name, sizeof(name), "log-%016llu.bin", static_cast<unsigned long long>(n));
  return name;
}
std::string snapshot_file(uint64_t n) {
  char name[64];
  std::snprintf(name, sizeof(name), "snapshot-%016llu.bin", static_cast<unsigned long long>(n));
  return name;
}

std::string read_file(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  return {std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
}
void write_file(const std::string& path, const std::string& contents) {
  std::ofstream(path, std::ios::binary | std::ios::trunc) << contents;
}
void flip_byte(const std::string& path, uint64_t offset) {
  std::string data = read_file(path);
  ASSERT_LT(offset, data.size());
  data[offset] = char(data[offset] ^ 0x5A);
  write_file(path, data);
}
std::set<std::string> files_in(const std::string& dir) {
  std::set<std::string> names;
  for (const auto& e : fs::directory_iterator(dir)) names.insert(e.path().filename().string());
  return names;
}

// The state a test snapshots: one string, written whole.
std::function<void(SnapshotSink&)> writes(std::string state) {
  return [state = std::move(state)](SnapshotSink& sink) { sink.write(bytes(state)); };
}

struct Recovered {
  RecoveryStats stats;
  bool read_state_called = false;
  std::string state;
  std::vector<Record> records;
};

Recovered recover(const std::string& dir, const RecoveryOptions& options = {}) {
  Recovered r;
  r.stats = Journal::recover(
      dir,
      [&](SnapshotSource& source) {
        r.read_state_called = true;
        r.state.resize(source.remaining());
        source.read(std::as_writable_bytes(std::span(r.state.data(), r.state.size())));
      },
      [&](uint32_t type, std::span<const std::byte> payload) {
        r.records.emplace_back(type, std::string(reinterpret_cast<const char*>(payload.data()), payload.size()));
      },
      options);
  return r;
}

// Journal record size on disk: 16-byte header + payload, padded to 8.
constexpr uint64_t record_size(uint64_t payload) { return (16 + payload + 7) / 8 * 8; }

TEST(JournalTest, RecordsRoundTripAcrossSegments) {
  TempDir dir;
  const std::vector<Record> written = {
      {1, ""}, {2, "a"}, {3, "1234567"}, {4, "12345678"}, {5, "123456789"}, {6, std::string(1000, 'x')}};
  {
    Journal journal(dir.path(), /*sync=*/true);
    EXPECT_EQ(journal.segment(), 1u);                      // an empty directory starts at segment 1
    journal.append(written[0].first, bytes(written[0].second));
    journal.append(written[1].first, bytes(written[1].second));
    EXPECT_EQ(journal.rotate(), 2u);
    journal.append(written[2].first, bytes(written[2].second));
    journal.append(written[3].first, bytes(written[3].second));
    EXPECT_EQ(journal.rotate(), 3u);
    journal.append(written[4].first, bytes(written[4].second));
    journal.append(written[5].first, bytes(written[5].second));
    journal.commit();
  }
  const Recovered r = recover(dir.path());
  EXPECT_EQ(r.records, written);
  EXPECT_FALSE(r.stats.snapshot_loaded);
  EXPECT_EQ(r.stats.segments, 3u);
  EXPECT_EQ(r.stats.records, 6u);
  EXPECT_EQ(r.stats.bytes, record_size(0) + record_size(1) + record_size(7) + record_size(8) + record_size(9) +
                               record_size(1000));
  EXPECT_EQ(r.stats.truncated_bytes, 0u);
}

TEST(JournalTest, OneCommitMakesEveryRecordAppendedSinceTheLastDurable) {
  TempDir dir;
  Journal journal(dir.path(), /*sync=*/true);
  const std::string segment = dir.file(segment_file(journal.segment()));
  for (int i = 0; i < 100; ++i) journal.append(7, bytes("record " + std::to_string(i)));
  EXPECT_EQ(fs::file_size(segment), 0u);                   // still in the userspace buffer
  EXPECT_EQ(journal.commits(), 0u);
  journal.commit();
  EXPECT_EQ(journal.commits(), 1u);                        // one write + one fdatasync for 100
  EXPECT_EQ(journal.counters().records, 100u);
  EXPECT_EQ(journal.bytes_written(), fs::file_size(segment));
  EXPECT_GT(journal.commit_seconds(), 0.0);
  journal.commit();                                        // nothing new: not a commit
  EXPECT_EQ(journal.commits(), 1u);

  const Recovered r = recover(dir.path());                 // the journal is still open: a crash
  ASSERT_EQ(r.records.size(), 100u);
  EXPECT_EQ(r.records[0], Record(7, "record 0"));
  EXPECT_EQ(r.records[99], Record(7, "record 99"));
}

TEST(JournalTest, FullBufferIsWrittenOutAndABiggerRecordGrowsIt) {
  TempDir dir;
  {
    Journal journal(dir.path(), /*sync=*/false, /*buffer_bytes=*/64);
    journal.append(1, bytes(std::string(40, 'a')));          // 56 bytes: buffer holds 56
    journal.append(2, bytes(std::string(40, 'b')));          // 8 left: write out, holds 56
    journal.append(3, bytes(std::string(40, 'c')));          // write out, holds 56
    EXPECT_EQ(journal.counters().buffer_writes, 2u);
    EXPECT_EQ(journal.bytes_written(), 2 * record_size(40));
    journal.append(4, bytes(std::string(1000, 'd')));        // write out, grow to 1016
    EXPECT_EQ(journal.counters().buffer_writes, 3u);
    journal.commit();
    EXPECT_EQ(journal.bytes_written(), 3 * record_size(40) + record_size(1000));
  }
  const Recovered r = recover(dir.path());
  EXPECT_THAT(r.records, ElementsAre(Record(1, std::string(40, 'a')), Record(2, std::string(40, 'b')),
                                     Record(3, std::string(40, 'c')), Record(4, std::string(1000, 'd'))));
}

TEST(RecoveryTest, RecordTornInTheLastSegmentIsCutAndNewAppendsGoToANewSegment) {
  TempDir dir;
  {
    Journal journal(dir.path(), /*sync=*/true);
    for (int i = 0; i < 5; ++i) journal.append(1, bytes(std::string(100, char('0' + i))));  // 120 bytes each
    journal.commit();
  }
  const std::string segment = dir.file(segment_file(1));
  fs::resize_file(segment, 4 * 120 + 50);                  // the crash tore record 5
  const Recovered r = recover(dir.path());
  EXPECT_EQ(r.records.size(), 4u);
  EXPECT_EQ(r.records.back(), Record(1, std::string(100, '3')));
  EXPECT_EQ(r.stats.truncated_bytes, 50u);
  EXPECT_EQ(r.stats.truncated_segment, segment);
  EXPECT_EQ(fs::file_size(segment), 4u * 120);             // cut to the last good record

  {
    Journal journal(dir.path(), /*sync=*/true);
    EXPECT_EQ(journal.segment(), 2u);                      // after the highest on disk
    journal.append(2, bytes("after the crash"));
    journal.commit();
  }
  const Recovered again = recover(dir.path());
  ASSERT_EQ(again.records.size(), 5u);
  EXPECT_EQ(again.records.back(), Record(2, "after the crash"));
  EXPECT_EQ(again.stats.truncated_bytes, 0u);
}

TEST(RecoveryTest, CorruptLastRecordIsCutAndTheGoodPrefixReturned) {
  TempDir dir;
  {
    Journal journal(dir.path(), /*sync=*/true);
    for (int i = 0; i < 5; ++i) journal.append(1, bytes(std::string(100, char('0' + i))));
    journal.commit();
  }
  const std::string segment = dir.file(segment_file(1));
  flip_byte(segment, 4 * 120 + 16 + 30);                   // inside record 5's payload
  const Recovered r = recover(dir.path());
  EXPECT_EQ(r.records.size(), 4u);
  EXPECT_EQ(r.stats.truncated_bytes, 120u);
  EXPECT_EQ(fs::file_size(segment), 4u * 120);
}

TEST(RecoveryTest, CorruptRecordInAnEarlierSegmentThrowsNamingFileAndOffset) {
  TempDir dir;
  {
    Journal journal(dir.path(), /*sync=*/true);
    for (int i = 0; i < 3; ++i) journal.append(1, bytes(std::string(100, 'x')));
    journal.rotate();
    journal.append(1, bytes("in segment 2"));
    journal.commit();
  }
  flip_byte(dir.file(segment_file(1)), 120 + 16 + 5);        // record 2 of segment 1
  try {
    recover(dir.path());
    FAIL() << "recovery accepted a corrupt record before the last segment";
  } catch (const std::runtime_error& e) {
    EXPECT_THAT(e.what(), HasSubstr(segment_file(1)));
    EXPECT_THAT(e.what(), HasSubstr("offset 120"));
  }
  EXPECT_EQ(fs::file_size(dir.file(segment_file(1))), 3u * 120);  // nothing was cut
}

// Five 100-byte records (120 bytes each on disk) in segment 1, two more in segment 2.
void write_two_segments(const std::string& dir) {
  Journal journal(dir, /*sync=*/true);
  for (int i = 0; i < 5; ++i) journal.append(1, bytes(std::string(100, char('0' + i))));
  journal.rotate();
  journal.append(1, bytes(std::string(100, '5')));
  journal.append(2, bytes(std::string(100, '6')));
  journal.commit();
}

// Counts each type-1 record as 10 transitions, the others as none.
RecoveryOptions counting(bool accept_loss) {
  return {accept_loss, [](uint32_t type, std::span<const std::byte>) -> uint64_t { return type == 1 ? 10 : 0; }};
}

TEST(RecoveryTest, TwoBytesFlippedMidSegmentAreRefusedWithSegmentOffsetAndWhatIsAtStake) {
  TempDir dir;
  {
    Journal journal(dir.path(), /*sync=*/true);
    for (int i = 0; i < 5; ++i) journal.append(i == 4 ? 2 : 1, bytes(std::string(100, char('0' + i))));
    journal.commit();
  }
  const std::string segment = dir.file(segment_file(1));
  flip_byte(segment, 120 + 16 + 40);                        // two bytes inside record 2's payload:
  flip_byte(segment, 120 + 16 + 41);                        // records 3, 4 (type 1) and 5 (type 2) follow
  try {
    recover(dir.path(), counting(false));
    FAIL() << "recovery took a corrupt record followed by valid ones for a crash tail";
  } catch (const JournalCorruption& e) {
    EXPECT_EQ(e.loss().segment, segment);
    EXPECT_EQ(e.loss().offset, 120u);
    EXPECT_EQ(e.loss().records, 3u);                        // records 3, 4, 5
    EXPECT_EQ(e.loss().transitions, 20u);                   // 3 and 4, 10 each
    EXPECT_EQ(e.loss().bytes, 4u * 120);
    EXPECT_THAT(e.what(), HasSubstr(segment_file(1)));
    EXPECT_THAT(e.what(), HasSubstr("byte offset 120"));
    EXPECT_THAT(e.what(), HasSubstr("3 valid records holding 20 transitions"));
    EXPECT_THAT(e.what(), HasSubstr("--accept-loss"));
  }
  EXPECT_EQ(fs::file_size(segment), 5u * 120);              // nothing was cut
}

TEST(RecoveryTest, AcceptLossRecoversThePrefixAndReportsAndKeepsWhatWasCut) {
  TempDir dir;
  write_two_segments(dir.path());
  const std::string segment = dir.file(segment_file(1));
  flip_byte(segment, 2 * 120 + 4);                          // record 3's type: its checksum fails
  const Recovered r = recover(dir.path(), counting(true));
  ASSERT_EQ(r.records.size(), 2u);                          // records 1 and 2, nothing after the bad one
  EXPECT_EQ(r.records.back(), Record(1, std::string(100, '1')));
  ASSERT_TRUE(r.stats.loss.has_value());
  EXPECT_EQ(r.stats.loss->offset, 2u * 120);
  EXPECT_EQ(r.stats.loss->records, 4u);                     // records 4 and 5, then 6 and 7 in segment 2
  EXPECT_EQ(r.stats.loss->transitions, 30u);                // 4, 5, 6 are type 1; 7 is type 2
  EXPECT_EQ(r.stats.loss->later_segments, 1u);
  EXPECT_EQ(fs::file_size(segment), 2u * 120);
  // Kept, not deleted: the cut tail of segment 1 and the whole of segment 2, as .lost files.
  uint64_t lost_bytes = 0;
  for (const std::string& name : files_in(dir.path())) {
    if (name.find(".lost-") != std::string::npos) lost_bytes += fs::file_size(dir.file(name));
  }
  EXPECT_EQ(lost_bytes, 3u * 120 + 2u * 120);
  EXPECT_FALSE(fs::exists(dir.file(segment_file(2))));
  // The next start sees a clean log: the prefix, no loss.
  const Recovered again = recover(dir.path());
  EXPECT_EQ(again.records.size(), 2u);
  EXPECT_FALSE(again.stats.loss.has_value());
}

TEST(RecoveryTest, BadRecordInANonLastSegmentIsCorruptionEvenAtItsEnd) {
  TempDir dir;
  write_two_segments(dir.path());
  const std::string segment = dir.file(segment_file(1));
  flip_byte(segment, 4 * 120 + 16 + 3);                     // the last record of segment 1
  try {
    recover(dir.path(), counting(false));
    FAIL() << "recovery accepted a corrupt record before the last segment";
  } catch (const JournalCorruption& e) {
    EXPECT_EQ(e.loss().segment, segment);
    EXPECT_EQ(e.loss().offset, 4u * 120);
    EXPECT_EQ(e.loss().records, 2u);                        // segment 2's
    EXPECT_EQ(e.loss().transitions, 10u);
    EXPECT_EQ(e.loss().later_segments, 1u);
  }
  EXPECT_TRUE(fs::exists(dir.file(segment_file(2))));
}

TEST(RecoveryTest, GarbageAfterTheLastRecordOfTheLastSegmentIsStillATornTail) {
  TempDir dir;
  {
    Journal journal(dir.path(), /*sync=*/true);
    for (int i = 0; i < 3; ++i) journal.append(1, bytes(std::string(100, 'x')));
    journal.commit();
  }
  const std::string segment = dir.file(segment_file(1));
  std::ofstream(segment, std::ios::binary | std::ios::app) << std::string(200, '\x5A');  // no valid record
  const Recovered r = recover(dir.path(), counting(false));
  EXPECT_EQ(r.records.size(), 3u);
  EXPECT_EQ(r.stats.truncated_bytes, 200u);
  EXPECT_FALSE(r.stats.loss.has_value());
  EXPECT_EQ(fs::file_size(segment), 3u * 120);
}

// The log of a shard whose snapshot at segment 2 completed (segment 1 deleted), then more.
void write_snapshot_then_log(const std::string& dir) {
  Journal journal(dir, /*sync=*/true);
  journal.append(1, bytes("r1"));
  journal.snapshot_now(journal.rotate(), writes("state 2"));
  journal.append(1, bytes("r2"));
  journal.commit();
}

TEST(RecoveryTest, MissingManifestKeepsTheSnapshotAndRecoversFromIt) {
  TempDir dir;
  write_snapshot_then_log(dir.path());
  fs::remove(dir.file("MANIFEST"));
  const Recovered r = recover(dir.path());
  EXPECT_TRUE(r.stats.snapshot_loaded);
  EXPECT_EQ(r.state, "state 2");
  EXPECT_THAT(r.records, ElementsAre(Record(1, "r2")));
  EXPECT_THAT(r.stats.unmarked_snapshots, ElementsAre(snapshot_file(2)));
  EXPECT_THAT(r.stats.unmarked_choice, HasSubstr("newest whose checksum holds"));
  EXPECT_TRUE(fs::exists(dir.file(snapshot_file(2))));
}

// Recovered from snapshot 2 without a MANIFEST and without any segment from 2 on, the next
// journal must not open a segment below 2: recovery replays only segments from the snapshot.
TEST(RecoveryTest, AfterAManifestlessRecoveryNewRecordsGoWhereTheNextRecoveryReadsThem) {
  TempDir dir;
  write_snapshot_then_log(dir.path());
  fs::remove(dir.file("MANIFEST"));
  fs::remove(dir.file(segment_file(2)));
  EXPECT_EQ(recover(dir.path()).state, "state 2");
  {
    Journal journal(dir.path(), /*sync=*/true);
    EXPECT_GE(journal.segment(), 2u);
    journal.append(1, bytes("r3"));
    journal.commit();
  }
  const Recovered r = recover(dir.path());
  EXPECT_EQ(r.state, "state 2");
  EXPECT_THAT(r.records, ElementsAre(Record(1, "r3")));
}

TEST(RecoveryTest, MissingManifestWithACorruptSnapshotRefusesNamingItAndDeletesNothing) {
  TempDir dir;
  write_snapshot_then_log(dir.path());
  fs::remove(dir.file("MANIFEST"));
  flip_byte(dir.file(snapshot_file(2)), 2);
  const std::set<std::string> before = files_in(dir.path());
  try {
    recover(dir.path());
    FAIL() << "recovery went on without the snapshot that holds segment 1";
  } catch (const std::runtime_error& e) {
    EXPECT_THAT(e.what(), HasSubstr(snapshot_file(2)));
    EXPECT_THAT(e.what(), HasSubstr("no MANIFEST"));
  }
  EXPECT_EQ(files_in(dir.path()), before);
}

TEST(RecoveryTest, MissingManifestWithTheWholeLogReplaysTheLogAndKeepsTheSnapshot) {
  TempDir dir;
  {
    Journal journal(dir.path(), /*sync=*/true);
    journal.append(1, bytes("r1"));
    journal.commit();
  }
  {  // as if a child had renamed its snapshot and the parent died before the MANIFEST
    TempDir other;
    Journal elsewhere(other.path(), /*sync=*/false);
    elsewhere.snapshot_now(elsewhere.segment(), writes("state B"));
    fs::copy_file(other.file(snapshot_file(1)), dir.file(snapshot_file(2)));
  }
  const Recovered r = recover(dir.path());
  EXPECT_FALSE(r.read_state_called);
  EXPECT_THAT(r.records, ElementsAre(Record(1, "r1")));
  EXPECT_THAT(r.stats.unmarked_snapshots, ElementsAre(snapshot_file(2)));
  EXPECT_TRUE(fs::exists(dir.file(snapshot_file(2))));
}

TEST(RecoveryTest, LogWithoutItsBeginningAndNoSnapshotIsRefused) {
  TempDir dir;
  write_snapshot_then_log(dir.path());
  fs::remove(dir.file("MANIFEST"));
  fs::remove(dir.file(snapshot_file(2)));
  try {
    recover(dir.path());
    FAIL() << "recovery replayed a log whose beginning is gone";
  } catch (const std::runtime_error& e) {
    EXPECT_THAT(e.what(), HasSubstr("starts at " + segment_file(2)));
  }
  const Recovered r = recover(dir.path(), counting(true));   // knowingly
  EXPECT_THAT(r.records, ElementsAre(Record(1, "r2")));
}

TEST(SnapshotTest, RecoveryLoadsTheSnapshotThenOnlyTheRecordsAfterTheRotation) {
  TempDir dir;
  {
    Journal journal(dir.path(), /*sync=*/true);
    journal.append(1, bytes("r1"));                        // in state A
    journal.append(1, bytes("r2"));                        // in state A
    const uint64_t segment = journal.rotate();             // 2
    journal.start_snapshot(segment, writes("state A"));
    journal.append(1, bytes("r3"));                        // while the child writes
    journal.commit();
    EXPECT_TRUE(journal.wait_snapshot());
    journal.append(1, bytes("r4"));
    journal.commit();
  }
  const Recovered r = recover(dir.path());
  EXPECT_TRUE(r.stats.snapshot_loaded);
  EXPECT_EQ(r.stats.snapshot_segment, 2u);
  EXPECT_EQ(r.state, "state A");
  EXPECT_THAT(r.records, ElementsAre(Record(1, "r3"), Record(1, "r4")));
}

TEST(SnapshotTest, FailedChildChangesNoManifestAndTheOldStateIsRecovered) {
  TempDir dir;
  Journal journal(dir.path(), /*sync=*/true);
  journal.snapshot_now(journal.segment(), writes("state A"));   // MANIFEST -> snapshot 1
  const std::string manifest = read_file(dir.file("MANIFEST"));
  journal.append(1, bytes("r1"));
  const uint64_t segment = journal.rotate();             // 2
  journal.start_snapshot(segment, [](SnapshotSink& sink) {
    sink.write(bytes("half of state B"));
    throw std::runtime_error("table unreadable");
  });
  EXPECT_FALSE(journal.wait_snapshot());
  EXPECT_EQ(journal.counters().snapshots_failed, 1u);
  EXPECT_EQ(journal.counters().snapshots_completed, 1u);  // only state A
  EXPECT_THAT(journal.last_snapshot_error(), HasSubstr("table unreadable"));
  EXPECT_EQ(read_file(dir.file("MANIFEST")), manifest);
  EXPECT_EQ(files_in(dir.path()),
            (std::set<std::string>{"MANIFEST", snapshot_file(1), segment_file(1), segment_file(2)}));

  const Recovered r = recover(dir.path());
  EXPECT_EQ(r.state, "state A");
  EXPECT_THAT(r.records, ElementsAre(Record(1, "r1")));
}

TEST(SnapshotTest, SnapshotNowThrowsWhenTheChildFails) {
  TempDir dir;
  Journal journal(dir.path(), /*sync=*/true);
  EXPECT_THROW(journal.snapshot_now(journal.segment(), [](SnapshotSink&) { throw std::runtime_error("no"); }),
               std::runtime_error);
  EXPECT_FALSE(fs::exists(dir.file("MANIFEST")));
}

TEST(SnapshotTest, SnapshotFileTheManifestDoesNotNameIsIgnored) {
  TempDir dir, other;
  {
    Journal elsewhere(other.path(), /*sync=*/false);
    elsewhere.snapshot_now(elsewhere.segment(), writes("state B"));  // a valid snapshot file
  }
  uint64_t planted = 0;
  {
    Journal journal(dir.path(), /*sync=*/true);
    journal.snapshot_now(journal.segment(), writes("state A"));
    journal.append(1, bytes("r1"));
    planted = journal.rotate();
    journal.append(1, bytes("r2"));
    journal.commit();
  }
  // As if a child had renamed its snapshot and the parent died before the MANIFEST.
  fs::copy_file(other.file(snapshot_file(1)), dir.file(snapshot_file(planted)));
  const Recovered r = recover(dir.path());
  EXPECT_EQ(r.state, "state A");
  EXPECT_THAT(r.records, ElementsAre(Record(1, "r1"), Record(1, "r2")));
  EXPECT_FALSE(fs::exists(dir.file(snapshot_file(planted))));  // removed as garbage
}

TEST(SnapshotTest, SuccessfulSnapshotDeletesOlderSnapshotsAndSegments) {
  TempDir dir;
  Journal journal(dir.path(), /*sync=*/true);
  journal.append(1, bytes("r1"));
  journal.snapshot_now(journal.rotate(), writes("state 2"));  // segment 2
  EXPECT_EQ(files_in(dir.path()), (std::set<std::string>{"MANIFEST", snapshot_file(2), segment_file(2)}));
  journal.append(1, bytes("r2"));
  journal.rotate();                                        // 3
  journal.append(1, bytes("r3"));
  const uint64_t segment = journal.rotate();               // 4
  journal.start_snapshot(segment, writes("state 4"));
  while (!journal.poll_snapshot()) std::this_thread::sleep_for(std::chrono::milliseconds(1));
  EXPECT_EQ(files_in(dir.path()), (std::set<std::string>{"MANIFEST", snapshot_file(4), segment_file(4)}));
  EXPECT_EQ(journal.counters().snapshots_completed, 2u);
  EXPECT_EQ(recover(dir.path()).state, "state 4");
}

TEST(RecoveryTest, LeftoverTmpFilesAreIgnoredAndRemoved) {
  TempDir dir;
  {
    Journal journal(dir.path(), /*sync=*/true);
    journal.snapshot_now(journal.segment(), writes("state A"));
    journal.append(1, bytes("r1"));
    journal.commit();
  }
  write_file(dir.file("MANIFEST.tmp"), "polyak-replay-journal 1\nsnapshot snapshot-0000000000000009.bin\n");
  write_file(dir.file(snapshot_file(9) + ".tmp"), "half a snapshot");
  const Recovered r = recover(dir.path());
  EXPECT_EQ(r.state, "state A");
  EXPECT_THAT(r.records, ElementsAre(Record(1, "r1")));
  EXPECT_EQ(r.stats.files_removed, 2u);
  EXPECT_FALSE(fs::exists(dir.file("MANIFEST.tmp")));
  EXPECT_FALSE(fs::exists(dir.file(snapshot_file(9) + ".tmp")));
}

TEST(RecoveryTest, CorruptSnapshotThrowsNamingItBeforeReadStateSeesIt) {
  TempDir dir;
  {
    Journal journal(dir.path(), /*sync=*/true);
    journal.snapshot_now(journal.segment(), writes(std::string(5000, 's')));
  }
  flip_byte(dir.file(snapshot_file(1)), 1234);
  bool read_state_called = false;
  try {
    Journal::recover(dir.path(), [&](SnapshotSource&) { read_state_called = true; },
                     [](uint32_t, std::span<const std::byte>) {});
    FAIL() << "recovery accepted a corrupt snapshot";
  } catch (const std::runtime_error& e) {
    EXPECT_THAT(e.what(), HasSubstr(snapshot_file(1)));
  }
  EXPECT_FALSE(read_state_called);
}

TEST(RecoveryTest, ReadStateThatLeavesSnapshotBytesUnreadThrows) {
  TempDir dir;
  {
    Journal journal(dir.path(), /*sync=*/true);
    journal.snapshot_now(journal.segment(), writes("AB"));
  }
  EXPECT_THROW(Journal::recover(
                   dir.path(), [](SnapshotSource& source) { source.read_value<char>(); },  // reads "A" only
                   [](uint32_t, std::span<const std::byte>) {}),
               std::runtime_error);
  EXPECT_THROW(Journal::recover(
                   dir.path(), [](SnapshotSource& source) { source.read_value<uint32_t>(); },  // 4 > 2 bytes
                   [](uint32_t, std::span<const std::byte>) {}),
               std::runtime_error);
}

TEST(SnapshotTest, ParentKeepsServingWhileTheChildWrites) {
  TempDir dir;
  Journal journal(dir.path(), /*sync=*/true);
  std::string state(8 << 20, '\0');
  for (size_t i = 0; i < state.size(); ++i) state[i] = char(i * 31);
  const auto start = std::chrono::steady_clock::now();
  journal.start_snapshot(journal.segment(), [&state](SnapshotSink& sink) {
    std::this_thread::sleep_for(std::chrono::milliseconds(200));
    sink.write(bytes(state));
  });
  const auto returned = std::chrono::steady_clock::now() - start;
  EXPECT_LT(returned, std::chrono::milliseconds(100));
  EXPECT_FALSE(journal.poll_snapshot());                   // the child is still asleep
  EXPECT_TRUE(journal.snapshot_in_flight());
  journal.append(1, bytes("served meanwhile"));           // the parent journals and commits
  journal.commit();
  EXPECT_TRUE(journal.wait_snapshot());
  EXPECT_GE(std::chrono::steady_clock::now() - start, std::chrono::milliseconds(200));

  const Recovered r = recover(dir.path());
  EXPECT_TRUE(r.state == state);                           // (not EXPECT_EQ: 8 MiB diff on failure)
  EXPECT_THAT(r.records, ElementsAre(Record(1, "served meanwhile")));
}

TEST(SnapshotTest, StartRefusesASegmentWithRecordsOrASecondSnapshot) {
  TempDir dir;
  Journal journal(dir.path(), /*sync=*/false);
  journal.append(1, bytes("r1"));
  // The snapshot would hold r1 and recovery would replay it again.
  EXPECT_THROW(journal.start_snapshot(journal.segment(), writes("A")), std::invalid_argument);
  const uint64_t segment = journal.rotate();
  EXPECT_THROW(journal.start_snapshot(segment + 1, writes("A")), std::invalid_argument);
  journal.start_snapshot(segment, [](SnapshotSink& sink) {
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
    sink.write(bytes("A"));
  });
  EXPECT_THROW(journal.start_snapshot(segment, writes("A")), std::logic_error);
  EXPECT_TRUE(journal.wait_snapshot());
}

}  // namespace
}  // namespace polyak::replay
