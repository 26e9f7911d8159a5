// The replay table: a FIFO ring of transitions with uniform sampling over what it stores.
#include "replay/table.h"

#include <gtest/gtest.h>

#include <array>
#include <functional>
#include <string>
#include <set>
#include <stdexcept>
#include <vector>

#include "common/rng.h"
#include "replay/checkpointing/journal.h"
#include "tests/support/files.h"

namespace polyak::replay {
namespace {

constexpr int kObsDim = 3;
constexpr int kActionDim = 2;

// A transition whose every field is derived from `id`, so a stored one tells which insert
// it came from.
struct Numbered {
  explicit Numbered(int id)
      : obs{float(id), float(id) + 0.25f, float(id) + 0.5f},
        action{-0.5f, 0.5f},
        next_obs{float(id) + 1, float(id) + 1.25f, float(id) + 1.5f},
        reward(float(id) * 10),
        discount(id % 2 ? 0.0f : 0.99f),
        terminated(id % 2 == 1),
        truncated(id % 3 == 0) {}

  TransitionView view() const {
    return {obs, action, reward, discount, next_obs, terminated, truncated};
  }

  std::array<float, kObsDim> obs;
  std::array<float, kActionDim> action;
  std::array<float, kObsDim> next_obs;
  float reward;
  float discount;
  bool terminated;
  bool truncated;
};

void insert_numbered(Table& table, int first, int last) {
  for (int id = first; id <= last; ++id) table.insert(Numbered(id).view());
}

// Draws slots.size() slots (the default selector: uniform).
void draw(Table& table, Rng& rng, std::vector<int64_t>& slots) {
  std::vector<double> probabilities(slots.size());
  table.sample(rng, slots, probabilities);
}

TEST(TableTest, SizeGrowsWithInsertsUpToCapacityThenStays) {
  Table table(4, kObsDim, kActionDim);
  EXPECT_EQ(table.size(), 0);
  insert_numbered(table, 0, 2);
  EXPECT_EQ(table.size(), 3);     // below capacity: one slot per insert
  insert_numbered(table, 3, 3);
  EXPECT_EQ(table.size(), 4);     // full
  insert_numbered(table, 4, 9);
  EXPECT_EQ(table.size(), 4);     // full stays full
  EXPECT_EQ(table.inserts(), 10); // every insert is counted, evicted or not
  EXPECT_EQ(table.capacity(), 4);
}

TEST(TableTest, EvictsOldestTransitionFirst) {
  Table table(3, kObsDim, kActionDim);
  insert_numbered(table, 0, 2);
  EXPECT_EQ(table.at(0).reward, 0.0f);   // 0 is the oldest
  insert_numbered(table, 3, 3);
  EXPECT_EQ(table.at(0).reward, 10.0f);  // 0 evicted: 1 is the oldest now
  EXPECT_EQ(table.at(2).reward, 30.0f);  // 3 is the newest
  insert_numbered(table, 4, 7);          // wraps the ring once more
  EXPECT_EQ(table.at(0).reward, 50.0f);  // stored: 5, 6, 7
  EXPECT_EQ(table.at(1).reward, 60.0f);
  EXPECT_EQ(table.at(2).reward, 70.0f);
}

TEST(TableTest, AtReturnsEveryFieldAsInserted) {
  Table table(8, kObsDim, kActionDim);
  insert_numbered(table, 4, 6);
  for (int index = 0; index < 3; ++index) {
    const Numbered want(4 + index);
    const TransitionView got = table.at(index);
    ASSERT_EQ(got.observation.size(), size_t(kObsDim));
    ASSERT_EQ(got.action.size(), size_t(kActionDim));
    ASSERT_EQ(got.next_observation.size(), size_t(kObsDim));
    for (int j = 0; j < kObsDim; ++j) {
      EXPECT_EQ(got.observation[j], want.obs[j]) << "index " << index << " component " << j;
      EXPECT_EQ(got.next_observation[j], want.next_obs[j]) << "index " << index << " component " << j;
    }
    for (int j = 0; j < kActionDim; ++j) EXPECT_EQ(got.action[j], want.action[j]);
    EXPECT_EQ(got.reward, want.reward);
    EXPECT_EQ(got.discount, want.discount);
    EXPECT_EQ(got.terminated, want.terminated);
    EXPECT_EQ(got.truncated, want.truncated);
  }
}

TEST(TableTest, AtRejectsIndicesOutsideWhatIsStored) {
  Table table(4, kObsDim, kActionDim);
  EXPECT_THROW(table.at(0), std::out_of_range);   // empty
  insert_numbered(table, 0, 1);
  EXPECT_NO_THROW(table.at(1));
  EXPECT_THROW(table.at(2), std::out_of_range);   // only 2 stored
  EXPECT_THROW(table.at(-1), std::out_of_range);
}

TEST(TableTest, SlotViewsMatchAtBeforeTheRingWraps) {
  Table table(8, kObsDim, kActionDim);
  insert_numbered(table, 0, 4);
  for (int64_t slot = 0; slot < 5; ++slot) {
    EXPECT_EQ(table.reward(slot), table.at(slot).reward);  // before wrapping, slot = index
    EXPECT_EQ(table.observation(slot)[0], table.at(slot).observation[0]);
  }
}

TEST(TableTest, SamplesOnlyOccupiedSlotsBeforeTheRingWraps) {
  Table table(100, kObsDim, kActionDim);
  insert_numbered(table, 0, 6);  // 7 of 100 slots occupied
  Rng rng(42);
  std::vector<int64_t> slots(10000);
  draw(table, rng, slots);
  std::set<int64_t> seen;
  for (int64_t s : slots) {
    ASSERT_GE(s, 0);
    ASSERT_LT(s, 7) << "sampled an empty slot";
    seen.insert(s);
  }
  EXPECT_EQ(seen.size(), 7u);  // and every occupied slot comes up
}

TEST(TableTest, SamplesEveryPhysicalSlotAfterTheRingWraps) {
  Table table(5, kObsDim, kActionDim);
  insert_numbered(table, 0, 11);
  Rng rng(7);
  std::vector<int64_t> slots(5000);
  draw(table, rng, slots);
  std::set<int64_t> seen(slots.begin(), slots.end());
  EXPECT_EQ(seen, (std::set<int64_t>{0, 1, 2, 3, 4}));
}

TEST(TableTest, UniformSamplingFrequenciesAreFlat) {
  constexpr int kStored = 20;
  constexpr int kDraws = 200000;
  Table table(kStored, kObsDim, kActionDim);
  insert_numbered(table, 0, kStored + 6);  // wrapped: all 20 slots hold a transition
  Rng rng(12345);
  std::vector<int64_t> slots(kDraws);
  draw(table, rng, slots);
  std::array<int, kStored> hits{};
  for (int64_t s : slots) ++hits[size_t(s)];

  // Pearson's chi-square statistic against the flat distribution, 19 degrees of freedom:
  // mean 19, standard deviation about 6.2; 50 is exceeded with probability below 1e-4.
  const double expected = double(kDraws) / kStored;  // 10000 per slot
  double chi2 = 0;
  for (int h : hits) chi2 += (h - expected) * (h - expected) / expected;
  EXPECT_LT(chi2, 50.0);
  for (int slot = 0; slot < kStored; ++slot) {
    EXPECT_NEAR(hits[slot], expected, 0.05 * expected) << "slot " << slot;  // within 5%
  }
}

TEST(TableTest, SamplingIsReproducibleFromTheSeed) {
  Table table(50, kObsDim, kActionDim);
  insert_numbered(table, 0, 49);
  Rng a(99), b(99);
  std::vector<int64_t> first(64), second(64);
  draw(table, a, first);
  draw(table, b, second);
  EXPECT_EQ(first, second);
}

TEST(TableTest, AllocatesAllItsMemoryAtConstruction) {
  Table table(10, kObsDim, kActionDim);
  // Per slot: 2 * obs + action + reward + discount floats, 2 flag bytes, key and origin
  // words; the uniform selector keeps nothing per slot.
  const size_t per_slot = (2 * kObsDim + kActionDim + 2) * sizeof(float) + 2 + 2 * sizeof(uint64_t);
  EXPECT_EQ(table.memory_bytes(), 10 * per_slot);
  insert_numbered(table, 0, 30);
  EXPECT_EQ(table.memory_bytes(), 10 * per_slot);  // unchanged by inserts
}

TEST(TableTest, KeysNameItemsUntilTheyAreEvicted) {
  Table table(3, kObsDim, kActionDim);
  EXPECT_EQ(table.insert(Numbered(0).view()), 0u);  // keys are insert indices
  EXPECT_EQ(table.insert(Numbered(1).view()), 1u);
  EXPECT_EQ(table.slot_of(1), 1);
  EXPECT_EQ(table.slot_of(2), -1);                  // not inserted yet
  insert_numbered(table, 2, 4);                     // stored: keys 2, 3, 4
  EXPECT_EQ(table.slot_of(0), -1);                  // evicted
  EXPECT_EQ(table.slot_of(1), -1);                  // evicted
  EXPECT_EQ(table.slot_of(4), 1);                   // key 4 went to slot 4 % 3
  EXPECT_EQ(table.reward(table.slot_of(3)), 30.0f);
  EXPECT_EQ(table.key(table.slot_of(3)), 3u);
}

TEST(TableTest, OriginRecordsActorAndSequence) {
  Table table(4, kObsDim, kActionDim);
  table.insert(Numbered(0).view(), pack_origin(7, 123456789012));
  EXPECT_EQ(origin_actor(table.origin(0)), 7u);
  EXPECT_EQ(origin_sequence(table.origin(0)), 123456789012u);
}

TEST(TableTest, RestorePositionRejectsImpossibleRings) {
  Table table(4, kObsDim, kActionDim);
  EXPECT_NO_THROW(table.restore_position({4, 2, 10}));        // full, wrapped: next = 10 % 4
  EXPECT_NO_THROW(table.restore_position({3, 3, 3}));         // filling
  EXPECT_THROW(table.restore_position({5, 1, 5}), std::invalid_argument);   // above capacity
  EXPECT_THROW(table.restore_position({4, 1, 10}), std::invalid_argument);  // next != inserts % 4
  EXPECT_THROW(table.restore_position({2, 2, 9}), std::invalid_argument);   // not full yet wrapped
}

TEST(TableTest, ConstructorRejectsNonPositiveSizes) {
  EXPECT_THROW(Table(0, kObsDim, kActionDim), std::invalid_argument);   // no capacity
  EXPECT_THROW(Table(-5, kObsDim, kActionDim), std::invalid_argument);  // negative capacity
  EXPECT_THROW(Table(10, 0, kActionDim), std::invalid_argument);        // no observation
  EXPECT_THROW(Table(10, kObsDim, 0), std::invalid_argument);           // no action
  EXPECT_THROW(Table(10, -1, -1), std::invalid_argument);
}

TEST(TableTest, ConstructorErrorNamesTheValuesGiven) {
  try {
    Table table(0, 3, 1);
    FAIL() << "expected std::invalid_argument";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("0, 3, 1"), std::string::npos) << e.what();
  }
}

// ---- snapshots -----------------------------------------------------------------------------

// Writes table.save into a real snapshot in `dir` (through the journal's forked writer) and
// gives it back to `restore`.
void snapshot_and_restore(const std::string& dir, const Table& table,
                          const std::function<void(SnapshotSource&, const Table::SnapshotShape&)>& restore) {
  const Table::SnapshotShape shape = table.snapshot_shape();
  {
    Journal journal(dir, /*sync=*/false);
    journal.snapshot_now(journal.rotate(), [&](SnapshotSink& sink) { table.save(sink); });
  }
  Journal::recover(
      dir, [&](SnapshotSource& source) { restore(source, shape); }, [](uint32_t, std::span<const std::byte>) {});
}

TEST(TableTest, SaveAndRestoreRoundTripTransitionsPositionAndPriorities) {
  TempDir dir;
  Table table(4, kObsDim, kActionDim, make_prioritized_selector(4, /*priority_exponent=*/0.6));
  insert_numbered(table, 0, 5);                       // wrapped: holds 2..5, next slot 2
  table.selector().set_priority(table.slot_of(3), 7.0);
  table.selector().set_priority(table.slot_of(5), 0.5);
  Table restored(4, kObsDim, kActionDim, make_prioritized_selector(4, 0.6));
  snapshot_and_restore(dir.path().string(), table,
                       [&](SnapshotSource& source, const Table::SnapshotShape& shape) { restored.restore(source, shape); });
  EXPECT_EQ(restored.size(), 4);
  EXPECT_EQ(restored.inserts(), 6);
  for (int64_t i = 0; i < 4; ++i) {
    EXPECT_EQ(restored.at(i).reward, float(i + 2) * 10) << i;  // oldest first: 2, 3, 4, 5
  }
  EXPECT_EQ(restored.slot_of(1), -1);                 // evicted before the snapshot
  EXPECT_EQ(restored.selector().priority(restored.slot_of(3)), 7.0);
  EXPECT_EQ(restored.selector().priority(restored.slot_of(5)), 0.5);
  EXPECT_EQ(restored.selector().priority(restored.slot_of(2)), 1.0);
  EXPECT_EQ(restored.selector().max_priority(), 7.0);  // new items get 7 as before
  EXPECT_DOUBLE_EQ(restored.selector().mass(4), table.selector().mass(4));
  restored.insert(Numbered(6).view());                 // the ring continues where it was
  EXPECT_EQ(restored.at(3).reward, 60.0f);
  EXPECT_EQ(restored.selector().priority(restored.slot_of(6)), 7.0);
}

TEST(TableTest, RestoreRefusesASnapshotOfAnotherShapeNamingBoth) {
  TempDir dir;
  Table table(4, kObsDim, kActionDim);
  insert_numbered(table, 0, 1);
  Table other(8, kObsDim, kActionDim);
  try {
    snapshot_and_restore(dir.path().string(), table,
                         [&](SnapshotSource& source, const Table::SnapshotShape& shape) { other.restore(source, shape); });
    FAIL() << "expected std::runtime_error";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("holds capacity 4"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("configured with capacity 8"), std::string::npos) << e.what();
  }
}

// A table too large for this process to allocate says how many bytes it needed and what to
// change, not a bare std::bad_alloc. 2^40 transitions of 2^20-float observations: 2^62 bytes
// for the observations alone, beyond any address space, so the allocation fails at once.
TEST(TableTest, ATableThatCannotBeAllocatedNamesItsSizeAndTheKeyToChange) {
  const int64_t capacity = int64_t(1) << 40;
  const int obs_dim = 1 << 20;
  std::string error;
  try {
    Table table(capacity, obs_dim, 1);
  } catch (const std::runtime_error& e) {
    error = e.what();
  }
  EXPECT_NE(error.find("cannot allocate the replay table: 1099511627776 transitions"), std::string::npos) << error;
  EXPECT_NE(error.find(std::to_string(Table::storage_bytes(capacity, obs_dim, 1)) + " bytes"), std::string::npos) << error;
  EXPECT_NE(error.find("replay.capacity"), std::string::npos) << error;
  // Per transition: 2 x 3 observation, 1 action, reward and discount floats, 2 flags, key, origin.
  EXPECT_EQ(Table::storage_bytes(1, 3, 1), 9 * 4 + 2 + 16u);
}

}  // namespace
}  // namespace polyak::replay
