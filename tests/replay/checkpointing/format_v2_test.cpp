// The on-disk format of a shard's data directory (journal, snapshot, MANIFEST, SETTINGS)
// does not change with the code unnoticed: today's shard writes, byte for byte, format 3's
// witness for the same requests (tests/data/replay/format_v3/), and recovers both it and the
// directories the code before replay/checkpointing/ left (tests/data/replay/format_v2/).
// Format 3 changed the snapshot's header (the frame layout of image tables) and the insert
// requests the journal holds (TransitionBatch's frame fields); format 2 is still read.
#include "tests/replay/checkpointing/format_v2_history.h"

#include <gtest/gtest.h>

#include <filesystem>
#include <map>
#include <string>

#include "common/atomic_file.h"
#include "tests/support/files.h"

namespace polyak::replay {
namespace {

namespace fs = std::filesystem;

const fs::path kData = fs::path(POLYAK_TEST_DATA_DIR) / "replay";

ShardOptions options_for(const fs::path& dir, const std::string& endpoint) {
  ShardOptions base;
  base.selector = SelectorKind::kPrioritized;
  return format_v2::options(base, dir.string(), endpoint);
}

// File name -> bytes.
std::map<std::string, std::string> files_of(const fs::path& dir) {
  std::map<std::string, std::string> files;
  for (const auto& entry : fs::directory_iterator(dir)) {
    files[entry.path().filename().string()] = read_file(entry.path().string());
  }
  return files;
}

// A copy of a fixture to recover from (recovery deletes and truncates files).
fs::path copy_of(const std::string& fixture, const TempDir& dir) {
  const fs::path copy = dir.path() / fs::path(fixture).filename();
  fs::copy(kData / fixture, copy, fs::copy_options::recursive);
  return copy;
}

TEST(FormatV2Test, TheShardWritesTheBytesOfFormat3) {
  TempDir dir;
  zmq::context_t context(0);
  const fs::path work = dir.path() / "work";
  format_v2::write_journal(context, options_for(work, "inproc://v2-write-1"));
  EXPECT_EQ(files_of(work), files_of(kData / "format_v3" / "journal"));  // SETTINGS, log-…1.bin
  format_v2::write_snapshot_and_journal(context, options_for(work, "inproc://v2-write-2"));
  EXPECT_EQ(files_of(work), files_of(kData / "format_v3" / "snapshot_and_journal"));  // MANIFEST, snapshot, logs
}

// Each recovery test reads the old format's witness and today's.
class FormatRecoveryTest : public testing::TestWithParam<std::string> {};
INSTANTIATE_TEST_SUITE_P(Formats, FormatRecoveryTest, testing::Values("format_v2", "format_v3"));

TEST_P(FormatRecoveryTest, RecoversAJournal) {
  TempDir dir;
  zmq::context_t context(0);
  ShardServer server(context, options_for(copy_of(GetParam() + "/journal", dir), "inproc://v2-journal"));
  const Table& table = server.table();
  EXPECT_EQ(table.size(), 16);                                   // 18 inserted into a ring of 16
  EXPECT_EQ(table.inserts(), 18);
  EXPECT_EQ(table.at(0).reward, 2.0f);                           // keys 0 and 1 evicted
  EXPECT_EQ(table.slot_of(1), -1);
  EXPECT_EQ(table.selector().priority(table.slot_of(4)), 0.25);  // as updated
  EXPECT_EQ(table.selector().priority(table.slot_of(9)), 6.0);
  EXPECT_EQ(table.selector().priority(table.slot_of(12)), 6.0);  // inserted after: the max
  EXPECT_EQ(table.selector().max_priority(), 6.0);
  EXPECT_EQ(server.limiter().inserts(), 18);
  EXPECT_EQ(server.limiter().samples(), 4.0);                    // the sample's charge
  server.serve_one(format_v2::peer(), format_v2::insert(5));    // the stream stands at 6:
  EXPECT_EQ(server.counters().duplicates, 1u);                   // batch 5 is a resend
  server.serve_one(format_v2::peer(), format_v2::insert(6));
  EXPECT_EQ(table.inserts(), 21);                                // batch 6 is the next
}

TEST_P(FormatRecoveryTest, RecoversASnapshotAndTheJournalAfterIt) {
  TempDir dir;
  zmq::context_t context(0);
  ShardServer server(context, options_for(copy_of(GetParam() + "/snapshot_and_journal", dir), "inproc://v2-snapshot"));
  const Table& table = server.table();
  EXPECT_EQ(table.size(), 16);
  EXPECT_EQ(table.inserts(), 24);                                // 18 in the snapshot, 6 journaled after
  EXPECT_EQ(table.at(0).reward, 8.0f);                           // keys 8-23 stored
  EXPECT_EQ(table.at(15).reward, 23.0f);
  EXPECT_EQ(table.selector().priority(table.slot_of(9)), 6.0);   // from the snapshot
  EXPECT_EQ(table.selector().priority(table.slot_of(17)), 3.0);  // from the journal
  EXPECT_EQ(table.selector().priority(table.slot_of(20)), 0.5);
  EXPECT_EQ(table.selector().max_priority(), 6.0);
  EXPECT_EQ(server.limiter().inserts(), 24);
  EXPECT_EQ(server.limiter().samples(), 4.0);
  server.serve_one(format_v2::peer(), format_v2::insert(7));    // the stream stands at 8
  EXPECT_EQ(server.counters().duplicates, 1u);
  server.serve_one(format_v2::peer(), format_v2::insert(9));    // 8 never arrived: a gap
  EXPECT_EQ(server.counters().resend_requests, 1u);
  EXPECT_EQ(table.inserts(), 24);
}

}  // namespace
}  // namespace polyak::replay
