// Image tables: each frame kept once, stacks rebuilt from frame indices, the oldest
// transitions evicted early when the frames run out, snapshots of frames and references.
#include <gtest/gtest.h>

#include <array>
#include <cstdint>
#include <functional>
#include <set>
#include <stdexcept>
#include <string>
#include <vector>

#include "common/rng.h"
#include "replay/checkpointing/journal.h"
#include "replay/table.h"
#include "tests/support/files.h"

namespace polyak::replay {
namespace {

constexpr int kFrameBytes = 5;
constexpr int kStack = 3;
constexpr int kActionDim = 1;

FrameLayout layout(int64_t frame_capacity) { return {kFrameBytes, kStack, frame_capacity}; }

// Frame number f: every byte f % 251 then its position, so frames differ and tell their number.
std::vector<uint8_t> frame_bytes(int f) {
  std::vector<uint8_t> bytes(kFrameBytes);
  for (int p = 0; p < kFrameBytes; ++p) bytes[size_t(p)] = uint8_t((f + p) % 251);
  return bytes;
}

// One insert message of an episode's steps first..first+count-1: frames first-kStack+1 ...
// first+count (clamped at 0, as a reset pads the stack with the first frame), and each
// transition's stacks by index into them: step t observes t-2, t-1, t, then t-1, t, t+1.
struct Message {
  Message(int first, int count) : first_frame(std::max(0, first - kStack + 1)) {
    for (int f = first_frame; f <= first + count; ++f) {
      const auto b = frame_bytes(f);
      frames.insert(frames.end(), b.begin(), b.end());
    }
    for (int t = first; t < first + count; ++t) {
      for (int j = 0; j < kStack; ++j) {
        obs.push_back(uint32_t(std::max(0, t - kStack + 1 + j) - first_frame));
        next.push_back(uint32_t(std::max(0, t - kStack + 2 + j) - first_frame));
      }
      steps.push_back(t);
    }
  }
  void insert_into(Table& table) const {
    table.add_frames(frames);
    for (size_t i = 0; i < steps.size(); ++i) {
      const float reward = float(steps[i]);
      table.insert({{}, action, reward, 0.99f, {}, false, false,
                    std::span(obs).subspan(i * kStack, kStack), std::span(next).subspan(i * kStack, kStack)});
    }
  }
  int first_frame;
  std::vector<uint8_t> frames;
  std::vector<uint32_t> obs, next;
  std::vector<int> steps;
  std::array<float, kActionDim> action{0.5f};
};

// The frame numbers of a stored slot's stack, read back from its bytes.
std::vector<int> stack_of(const Table& table, int64_t slot, bool next) {
  std::vector<int> numbers;
  for (int j = 0; j < kStack; ++j) {
    const auto bytes = table.frame(table.frame_id(slot, next, j));
    numbers.push_back(bytes[0]);
    for (int p = 0; p < kFrameBytes; ++p) EXPECT_EQ(bytes[size_t(p)], uint8_t((bytes[0] + p) % 251));
  }
  return numbers;
}

std::vector<int> expected_stack(int t, bool next) {
  std::vector<int> numbers;
  for (int j = 0; j < kStack; ++j) numbers.push_back(std::max(0, t - kStack + 1 + j + (next ? 1 : 0)));
  return numbers;
}

TEST(ImageTableTest, StoresEachFrameOnceAndRebuildsEveryStack) {
  Table table(100, kStack * kFrameBytes, kActionDim, nullptr, layout(1000));
  Message(0, 8).insert_into(table);
  Message(8, 8).insert_into(table);
  EXPECT_EQ(table.size(), 16);
  // 9 frames (0..8) for the first message, 8 + 2 older ones (6..16) for the second.
  EXPECT_EQ(table.frames_inserted(), 9u + 11u);
  EXPECT_EQ(table.frames_in_use(), 20u);
  for (int64_t slot = 0; slot < 16; ++slot) {
    const int t = int(table.reward(slot));
    EXPECT_EQ(stack_of(table, slot, false), expected_stack(t, false)) << t;
    EXPECT_EQ(stack_of(table, slot, true), expected_stack(t, true)) << t;
  }
}

TEST(ImageTableTest, UsesAboutOneFrameATransitionNotTwoStacks) {
  // 64-transition messages of stacks of 3: (64 + 3) / 64 frames a transition, against the 6
  // that storing both stacks would take.
  Table table(10000, kStack * kFrameBytes, kActionDim, nullptr, layout(20000));
  for (int m = 0; m < 100; ++m) Message(m * 64, 64).insert_into(table);
  EXPECT_EQ(table.size(), 6400);
  EXPECT_LE(double(table.frames_inserted()) / 6400.0, 67.0 / 64.0);
}

TEST(ImageTableTest, EvictsTheOldestTransitionsWhenTheFramesRunOut) {
  // Room for 100 transitions but only 30 frames: messages of 8 transitions bring 9-11.
  Table table(100, kStack * kFrameBytes, kActionDim, nullptr, layout(30));
  for (int m = 0; m < 10; ++m) Message(m * 8, 8).insert_into(table);
  EXPECT_EQ(table.inserts(), 80);
  EXPECT_LE(table.frames_in_use(), 30u);
  EXPECT_LT(table.size(), 80);
  EXPECT_GE(table.size(), 16);  // two whole messages fit
  // The stored ones are the newest, each with its stacks intact; the evicted are stale.
  for (int64_t i = 0; i < table.size(); ++i) {
    const int64_t slot = (table.inserts() - table.size() + i) % 100;
    const int t = int(table.reward(slot));
    EXPECT_EQ(t, 80 - table.size() + i);
    EXPECT_EQ(stack_of(table, slot, false), expected_stack(t, false)) << t;
    EXPECT_EQ(stack_of(table, slot, true), expected_stack(t, true)) << t;
  }
  EXPECT_EQ(table.slot_of(uint64_t(table.inserts() - table.size() - 1)), -1);
  // Sampling draws only what is stored, uniform and prioritized alike.
  Rng rng(3);
  std::vector<int64_t> slots(2000);
  std::vector<double> probabilities(slots.size());
  table.sample(rng, slots, probabilities);
  for (int64_t slot : slots) EXPECT_GE(int(table.reward(slot)), 80 - table.size());
}

TEST(ImageTableTest, PrioritizedSamplingNeverDrawsAnEarlyEvictedTransition) {
  Table table(100, kStack * kFrameBytes, kActionDim, make_prioritized_selector(100, 0.6), layout(30));
  for (int m = 0; m < 10; ++m) Message(m * 8, 8).insert_into(table);
  Rng rng(4);
  std::vector<int64_t> slots(2000);
  std::vector<double> probabilities(slots.size());
  table.sample(rng, slots, probabilities);
  for (size_t i = 0; i < slots.size(); ++i) {
    EXPECT_GE(int(table.reward(slots[i])), 80 - table.size());
    EXPECT_NEAR(probabilities[i], 1.0 / double(table.size()), 1e-12);
  }
  EXPECT_NEAR(table.selector().mass(table.size()), double(table.size()), 1e-9);
}

TEST(ImageTableTest, RefusesFramesItCannotHoldAndIndicesPastTheMessage) {
  Table table(100, kStack * kFrameBytes, kActionDim, nullptr, layout(10));
  EXPECT_THROW(table.add_frames(std::vector<uint8_t>(kFrameBytes * 11)), std::invalid_argument);  // > capacity
  EXPECT_THROW(table.add_frames(std::vector<uint8_t>(kFrameBytes + 1)), std::invalid_argument);   // partial
  EXPECT_THROW(table.add_frames({}), std::invalid_argument);
  table.add_frames(std::vector<uint8_t>(kFrameBytes * 2));
  const std::array<float, 1> action{0};
  const std::array<uint32_t, kStack> fine{0, 1, 1}, past{0, 1, 2}, short_stack{0, 1, 0};
  EXPECT_THROW(table.insert({{}, action, 0, 1, {}, false, false, past, fine}), std::out_of_range);
  EXPECT_THROW(table.insert({{}, action, 0, 1, {}, false, false, fine, std::span(short_stack).first(2)}),
               std::out_of_range);
  EXPECT_EQ(table.size(), 0);
  table.insert({{}, action, 0, 1, {}, false, false, fine, fine});
  EXPECT_EQ(table.size(), 1);
  Table floats(10, 3, 1);
  EXPECT_THROW(floats.add_frames(std::vector<uint8_t>(3)), std::logic_error);
  EXPECT_THROW(Table(10, kStack * kFrameBytes + 1, 1, nullptr, layout(10)), std::invalid_argument);  // not whole stacks
  EXPECT_THROW(Table(10, kStack * kFrameBytes, 1, nullptr, layout(0)), std::invalid_argument);
}

TEST(ImageTableTest, StorageBytesCountFramesOnceAndTheReferences) {
  // Actions, reward, discount (4 B each), two flags, key and origin; a frame base and 2 x 3
  // indices; then the frames.
  const uint64_t per_transition = 3 * 4 + 2 + 16 + 8 + 6 * 4;
  EXPECT_EQ(Table::storage_bytes(10, kStack * kFrameBytes, 1, layout(25)), 10 * per_transition + 25 * kFrameBytes);
  Table table(10, kStack * kFrameBytes, 1, nullptr, layout(25));
  EXPECT_GE(table.memory_bytes(), Table::storage_bytes(10, kStack * kFrameBytes, 1, layout(25)));
}

TEST(ImageTableTest, FrameLayoutOfASpaceDerivesRoomForEveryMessage) {
  Space image;
  image.dtype = Dtype::kUint8;
  image.shape = {4, 96, 96, 1};
  image.frames = 4;
  image.low.assign(4 * 96 * 96, 0);
  image.high.assign(4 * 96 * 96, 255);
  const FrameLayout f = frame_layout(image, 1000000, 0, 64, 3);
  EXPECT_EQ(f.frame_bytes, 96 * 96);
  EXPECT_EQ(f.stack, 4);
  // capacity x (1 + (4 + 3) / 64) and one message of two unshared stacks a transition.
  EXPECT_EQ(f.frame_capacity, 1000000 + 109375 + 2 * 4 * 64);
  EXPECT_EQ(frame_layout(image, 10, 77, 64, 3).frame_capacity, 77);
  EXPECT_FALSE(frame_layout(Space({0, 0}, {1, 1}), 10).images());
  // About 10 GB for a million transitions of 96 x 96 grey stacks of 4, not 70.
  const double gb = double(Table::storage_bytes(1000000, 4 * 96 * 96, 2, f)) / 1e9;
  EXPECT_LT(gb, 11.0);
  EXPECT_GT(double(Table::storage_bytes(1000000, 4 * 96 * 96, 2)) / 1e9, 70.0);
}

// ---- snapshots -----------------------------------------------------------------------------

void snapshot_and_restore(const std::string& dir, const Table& table, Table& restored) {
  const Table::SnapshotShape shape = table.snapshot_shape();
  {
    Journal journal(dir, /*sync=*/false);
    journal.snapshot_now(journal.rotate(), [&](SnapshotSink& sink) { table.save(sink); });
  }
  Journal::recover(
      dir, [&](SnapshotSource& source) { restored.restore(source, shape); }, [](uint32_t, std::span<const std::byte>) {});
}

TEST(ImageTableTest, SnapshotsRoundTripFramesStacksPrioritiesAndAnEarlyEvictedWrappedRing) {
  TempDir dir;
  // 40 slots, 30 frames: the ring wraps in both, and transitions go early.
  Table table(40, kStack * kFrameBytes, kActionDim, make_prioritized_selector(40, 0.6), layout(30));
  for (int m = 0; m < 13; ++m) Message(m * 8, 8).insert_into(table);
  table.selector().set_priority(table.slot_of(uint64_t(table.inserts() - 1)), 5.0);
  Table restored(40, kStack * kFrameBytes, kActionDim, make_prioritized_selector(40, 0.6), layout(30));
  snapshot_and_restore(dir.path().string(), table, restored);
  ASSERT_EQ(restored.size(), table.size());
  EXPECT_EQ(restored.inserts(), table.inserts());
  EXPECT_EQ(restored.frames_inserted(), table.frames_inserted());
  for (int64_t i = 0; i < table.size(); ++i) {
    const int64_t slot = (table.inserts() - table.size() + i) % 40;
    EXPECT_EQ(restored.reward(slot), table.reward(slot));
    EXPECT_EQ(stack_of(restored, slot, false), stack_of(table, slot, false));
    EXPECT_EQ(stack_of(restored, slot, true), stack_of(table, slot, true));
    EXPECT_EQ(restored.selector().priority(slot), table.selector().priority(slot));
  }
  EXPECT_DOUBLE_EQ(restored.selector().mass(restored.size()), table.selector().mass(table.size()));
  // Both go on alike.
  Message(104, 8).insert_into(table);
  Message(104, 8).insert_into(restored);
  EXPECT_EQ(restored.size(), table.size());
  const int64_t newest = (table.inserts() - 1) % 40;
  EXPECT_EQ(stack_of(restored, newest, true), expected_stack(111, true));
}

TEST(ImageTableTest, RestoreRefusesAnotherFrameLayoutNamingBoth) {
  TempDir dir;
  Table table(40, kStack * kFrameBytes, kActionDim, nullptr, layout(30));
  Message(0, 8).insert_into(table);
  Table other(40, kStack * kFrameBytes, kActionDim, nullptr, layout(60));
  try {
    snapshot_and_restore(dir.path().string(), table, other);
    FAIL() << "expected std::runtime_error";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("30 frames"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("60 frames"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace polyak::replay
