// Cap'n Proto messages on the bus: round trips through bus::to_frame and
// bus::InboundMessage, frames ZeroMQ hands over unaligned, hostile bytes, and
// wire::check_batch on untrusted transition batches.
#include <capnp/any.h>
#include <capnp/message.h>
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <limits>
#include <memory>
#include <string>
#include <vector>
#include <zmq.hpp>

#include "common/bus.h"
#include "common/wire.h"
#include "polyak/proto/control.capnp.h"
#include "polyak/proto/episodes.capnp.h"
#include "polyak/proto/replay.capnp.h"
#include "polyak/proto/transitions.capnp.h"
#include "polyak/proto/weights.capnp.h"

namespace polyak {
namespace {

using ::testing::AllOf;
using ::testing::HasSubstr;

constexpr uint32_t kObsDim = 3;
constexpr uint32_t kActionDim = 2;

// The arrays of a batch of n valid transitions, deterministic: every third one terminated
// (discount 0), every fifth truncated, actions spread over [-1, 1] including both ends.
struct BatchValues {
  explicit BatchValues(uint32_t n) : n(n) {
    for (uint32_t i = 0; i < n; ++i) {
      for (uint32_t j = 0; j < kObsDim; ++j) {
        obs.push_back(0.5f * float(i) - 0.25f * float(j));
        next_obs.push_back(0.5f * float(i + 1) - 0.25f * float(j));
      }
      for (uint32_t j = 0; j < kActionDim; ++j) actions.push_back(float(int((i * 7 + j * 3) % 21) - 10) / 10.0f);
      rewards.push_back(-1.5f * float(i));
      terminated.push_back(i % 3 == 2);
      truncated.push_back(i % 5 == 4);
      discounts.push_back(terminated.back() ? 0.0f : 0.99f);
    }
  }

  void write(proto::TransitionBatch::Builder b, uint32_t actor = 3, uint64_t sequence = 41) const {
    b.setActorId(actor);
    b.setSequence(sequence);
    b.setCount(n);
    b.setObsDim(kObsDim);
    b.setActionDim(kActionDim);
    wire::copy_into(b.initObservations(n * kObsDim), obs);
    wire::copy_into(b.initActions(n * kActionDim), actions);
    wire::copy_into(b.initRewards(n), rewards);
    wire::copy_into(b.initDiscounts(n), discounts);
    wire::copy_into(b.initNextObservations(n * kObsDim), next_obs);
    auto term = b.initTerminated(n);
    auto trunc = b.initTruncated(n);
    for (uint32_t i = 0; i < n; ++i) {
      term.set(i, terminated[i]);
      trunc.set(i, truncated[i]);
    }
  }

  uint32_t n;
  std::vector<float> obs, actions, rewards, discounts, next_obs;
  std::vector<bool> terminated, truncated;
};

std::vector<float> to_vector(std::span<const float> s) { return {s.begin(), s.end()}; }

void expect_batch_equals(proto::TransitionBatch::Reader b, const BatchValues& want) {
  EXPECT_EQ(b.getCount(), want.n);
  EXPECT_EQ(b.getObsDim(), kObsDim);
  EXPECT_EQ(b.getActionDim(), kActionDim);
  EXPECT_EQ(to_vector(wire::floats(b.getObservations())), want.obs);
  EXPECT_EQ(to_vector(wire::floats(b.getActions())), want.actions);
  EXPECT_EQ(to_vector(wire::floats(b.getRewards())), want.rewards);
  EXPECT_EQ(to_vector(wire::floats(b.getDiscounts())), want.discounts);
  EXPECT_EQ(to_vector(wire::floats(b.getNextObservations())), want.next_obs);
  ASSERT_EQ(b.getTerminated().size(), want.n);
  ASSERT_EQ(b.getTruncated().size(), want.n);
  for (uint32_t i = 0; i < want.n; ++i) {
    EXPECT_EQ(b.getTerminated()[i], want.terminated[i]) << "transition " << i;
    EXPECT_EQ(b.getTruncated()[i], want.truncated[i]) << "transition " << i;
  }
}

zmq::message_t insert_frame(const BatchValues& values) {
  capnp::MallocMessageBuilder message;
  values.write(message.initRoot<proto::ReplayRequest>().initInsert());
  return bus::to_frame(message);
}

// Opens `frame` and reads an insert the way the shard server does, inside bus::decode.
uint32_t read_insert(zmq::message_t frame) {
  bus::InboundMessage message(std::move(frame));
  return bus::decode([&] {
    auto request = message.root<proto::ReplayRequest>();
    if (!request.isInsert()) return 0u;
    auto b = request.getInsert();
    return uint32_t(wire::floats(b.getObservations()).size() + b.getTerminated().size() + b.getCount());
  });
}

std::string bad_message_of(zmq::message_t frame) {
  try {
    read_insert(std::move(frame));
  } catch (const bus::BadMessage& e) {
    return e.what();
  }
  return "(no BadMessage)";
}

zmq::message_t frame_of_words(std::initializer_list<uint64_t> words) {
  zmq::message_t frame(words.size() * 8);
  size_t i = 0;
  for (uint64_t w : words) std::memcpy(static_cast<char*>(frame.data()) + 8 * i++, &w, 8);
  return frame;
}

// ---- round trips ---------------------------------------------------------------------

TEST(MessagesTest, TransitionBatchInsideReplayRequestSurvivesTheTrip) {
  const BatchValues values(7);
  zmq::message_t frame = insert_frame(values);
  EXPECT_EQ(frame.size() % 8, 0u);  // whole words
  bus::InboundMessage message(std::move(frame));
  auto request = message.root<proto::ReplayRequest>();
  ASSERT_TRUE(request.isInsert());
  EXPECT_EQ(request.getInsert().getActorId(), 3u);
  EXPECT_EQ(request.getInsert().getSequence(), 41u);
  expect_batch_equals(request.getInsert(), values);
  EXPECT_EQ(wire::check_batch(request.getInsert(), kObsDim, kActionDim, 16), "");
}

TEST(MessagesTest, SampleRequestAndStatsRequestSurviveTheTrip) {
  capnp::MallocMessageBuilder sample;
  auto s = sample.initRoot<proto::ReplayRequest>().initSample();
  s.setRequestId(0xFEEDFACECAFEull);
  s.setBatchSize(256);
  bus::InboundMessage in(bus::to_frame(sample));
  ASSERT_TRUE(in.root<proto::ReplayRequest>().isSample());
  EXPECT_EQ(in.root<proto::ReplayRequest>().getSample().getRequestId(), 0xFEEDFACECAFEull);
  EXPECT_EQ(in.root<proto::ReplayRequest>().getSample().getBatchSize(), 256u);

  capnp::MallocMessageBuilder stats;
  stats.initRoot<proto::ReplayRequest>().setStats();
  bus::InboundMessage in_stats(bus::to_frame(stats));
  EXPECT_TRUE(in_stats.root<proto::ReplayRequest>().isStats());
}

TEST(MessagesTest, PolicyWeightsWithTensorsSurviveTheTrip) {
  const std::vector<float> w0 = {0.1f, -0.2f, 0.3f, -0.4f, 0.5f, -0.6f};  // 2 x 3
  const std::vector<float> b0 = {1e-8f, -3.5e7f};
  capnp::MallocMessageBuilder message;
  auto weights = message.initRoot<proto::Broadcast>().initWeights();
  weights.setVersion(17);
  weights.setUpdates(170);
  weights.setEnvSteps(12345);
  auto layers = weights.initLayers(2);
  layers[0].setName("actor.0.weight");
  layers[0].initShape(2).set(0, 2);
  layers[0].getShape().set(1, 3);
  wire::copy_into(layers[0].initValues(6), w0);
  layers[1].setName("actor.0.bias");
  layers[1].initShape(1).set(0, 2);
  wire::copy_into(layers[1].initValues(2), b0);

  bus::InboundMessage in(bus::to_frame(message));
  auto broadcast = in.root<proto::Broadcast>();
  ASSERT_TRUE(broadcast.isWeights());
  auto got = broadcast.getWeights();
  EXPECT_EQ(got.getVersion(), 17u);
  EXPECT_EQ(got.getUpdates(), 170u);
  EXPECT_EQ(got.getEnvSteps(), 12345u);
  ASSERT_EQ(got.getLayers().size(), 2u);
  EXPECT_EQ(std::string(got.getLayers()[0].getName().cStr()), "actor.0.weight");
  EXPECT_EQ(got.getLayers()[0].getShape().size(), 2u);
  EXPECT_EQ(got.getLayers()[0].getShape()[1], 3u);
  EXPECT_EQ(to_vector(wire::floats(got.getLayers()[0].getValues())), w0);
  EXPECT_EQ(std::string(got.getLayers()[1].getName().cStr()), "actor.0.bias");
  EXPECT_EQ(to_vector(wire::floats(got.getLayers()[1].getValues())), b0);
}

TEST(MessagesTest, EpisodeReportSurvivesTheTrip) {
  capnp::MallocMessageBuilder message;
  auto r = message.initRoot<proto::EpisodeReport>();
  r.setActorId(5);
  r.setEnvSteps(4000000000ull);
  r.setEpisodeReturn(-1234.5678901234);
  r.setLength(200);
  r.setPolicyVersion(99);
  r.setTerminated(true);
  bus::InboundMessage in(bus::to_frame(message));
  auto got = in.root<proto::EpisodeReport>();
  EXPECT_EQ(got.getActorId(), 5u);
  EXPECT_EQ(got.getEnvSteps(), 4000000000ull);
  EXPECT_EQ(got.getEpisodeReturn(), -1234.5678901234);  // Float64: bit for bit
  EXPECT_EQ(got.getLength(), 200u);
  EXPECT_EQ(got.getPolicyVersion(), 99u);
  EXPECT_TRUE(got.getTerminated());
}

TEST(MessagesTest, BroadcastShutdownSurvivesTheTrip) {
  capnp::MallocMessageBuilder message;
  message.initRoot<proto::Broadcast>().initShutdown().setReason("training finished");
  bus::InboundMessage in(bus::to_frame(message));
  auto broadcast = in.root<proto::Broadcast>();
  ASSERT_EQ(broadcast.which(), proto::Broadcast::SHUTDOWN);
  EXPECT_EQ(std::string(broadcast.getShutdown().getReason().cStr()), "training finished");
}

TEST(MessagesTest, ErrorReplySurvivesTheTrip) {
  capnp::MallocMessageBuilder message;
  auto e = message.initRoot<proto::ReplayReply>().initError();
  e.setReason("insert rejected: rewards[1] is not finite (NaN or Inf)");
  e.setRequestKind("insert");
  e.setActorId(2);
  e.setSequence(8);
  bus::InboundMessage in(bus::to_frame(message));
  auto reply = in.root<proto::ReplayReply>();
  ASSERT_TRUE(reply.isError());
  EXPECT_EQ(std::string(reply.getError().getRequestKind().cStr()), "insert");
  EXPECT_EQ(reply.getError().getSequence(), 8u);
}

TEST(MessagesTest, CopyIntoAnEmptyListIsANoOp) {
  capnp::MallocMessageBuilder message;
  auto t = message.initRoot<proto::Tensor>();
  wire::copy_into(t.initValues(0), std::vector<float>{});  // data() is null here
  EXPECT_EQ(t.asReader().getValues().size(), 0u);
}

// ---- alignment -----------------------------------------------------------------------

TEST(MessagesTest, UnalignedFrameIsReadCorrectly) {
  const BatchValues values(5);
  const zmq::message_t aligned = insert_frame(values);
  // The same bytes at an address 4 bytes past a word boundary, owned by the test: ZeroMQ
  // only promises byte alignment, Cap'n Proto needs 8.
  std::vector<uint64_t> storage(aligned.size() / 8 + 2);
  char* unaligned = reinterpret_cast<char*>(storage.data()) + 4;
  std::memcpy(unaligned, aligned.data(), aligned.size());
  zmq::message_t frame(unaligned, aligned.size(), [](void*, void*) {}, nullptr);
  ASSERT_EQ(reinterpret_cast<uintptr_t>(frame.data()) % 8, 4u);  // really unaligned

  bus::InboundMessage message(std::move(frame));
  auto request = message.root<proto::ReplayRequest>();
  ASSERT_TRUE(request.isInsert());
  expect_batch_equals(request.getInsert(), values);
  // The float views point into aligned storage, not into the odd frame.
  EXPECT_EQ(reinterpret_cast<uintptr_t>(wire::floats(request.getInsert().getRewards()).data()) % 4, 0u);
}

TEST(MessagesTest, SmallFrameHeldInsideTheZmqMessageIsReadCorrectly) {
  // ZeroMQ keeps frames of up to 33 bytes inside zmq_msg_t itself: the bytes move with
  // the message object, so the reader must look at them where InboundMessage keeps them.
  capnp::MallocMessageBuilder message;
  message.initRoot<proto::ReplayRequest>().setStats();
  const zmq::message_t built = bus::to_frame(message);
  ASSERT_LE(built.size(), 33u);  // 8 table + 8 root pointer + 16 struct
  zmq::message_t copy(built.data(), built.size());
  bus::InboundMessage in(std::move(copy));
  EXPECT_TRUE(in.root<proto::ReplayRequest>().isStats());
  EXPECT_EQ(in.size_bytes(), built.size());
}

// ---- hostile frames ------------------------------------------------------------------

TEST(MessagesTest, EmptyFrameIsABadMessage) {
  EXPECT_THAT(bad_message_of(zmq::message_t()), HasSubstr("empty frame"));
}

TEST(MessagesTest, FrameNotAWholeNumberOfWordsIsABadMessage) {
  EXPECT_THAT(bad_message_of(zmq::message_t("12345", 5)), HasSubstr("frame of 5 bytes is not a whole number"));
  zmq::message_t valid = insert_frame(BatchValues(2));
  EXPECT_THAT(bad_message_of(zmq::message_t(valid.data(), valid.size() - 4)),
              HasSubstr("not a whole number of 8-byte words"));
}

TEST(MessagesTest, GarbageBytesAreABadMessage) {
  const std::string text = "this is certainly not a Cap'n Proto message, just text!!";
  ASSERT_EQ(text.size() % 8, 0u);
  EXPECT_THROW(read_insert(zmq::message_t(text.data(), text.size())), bus::BadMessage);
  std::vector<unsigned char> ones(64, 0xFF);
  EXPECT_THROW(read_insert(zmq::message_t(ones.data(), ones.size())), bus::BadMessage);
}

TEST(MessagesTest, TruncatedFramesAreBadMessages) {
  zmq::message_t valid = insert_frame(BatchValues(6));
  const size_t words = valid.size() / 8;
  for (size_t keep : {size_t(1), size_t(2), words / 2, words - 1}) {
    SCOPED_TRACE(::testing::Message() << "first " << keep << " of " << words << " words");
    EXPECT_THROW(read_insert(zmq::message_t(valid.data(), keep * 8)), bus::BadMessage);
  }
}

TEST(MessagesTest, SegmentWithoutRootPointerIsABadMessageOnFieldAccess) {
  // One segment of zero words: the framing is valid, the root is missing.
  zmq::message_t frame = frame_of_words({0});
  bus::InboundMessage message(std::move(frame));  // framing checks pass
  EXPECT_THROW(bus::decode([&] { return message.root<proto::ReplayRequest>().which(); }), bus::BadMessage);
}

TEST(MessagesTest, OutOfBoundsPointerIsABadMessageOnFieldAccess) {
  // One segment of two words: a root struct pointer 1000 words past the segment's end.
  const uint64_t root = (uint64_t(1000) << 2) | (uint64_t(1) << 32) | (uint64_t(1) << 48);
  zmq::message_t frame = frame_of_words({uint64_t(2) << 32, root, 0});
  bus::InboundMessage message(std::move(frame));
  try {
    bus::decode([&] { return message.root<proto::ReplayRequest>().which(); });
    FAIL() << "expected BadMessage";
  } catch (const bus::BadMessage& e) {
    EXPECT_THAT(e.what(), HasSubstr("malformed Cap'n Proto message"));
  }
}

TEST(MessagesTest, ImpossibleSegmentCountIsABadMessageAtOnce) {
  // The segment table claims 2^31 segments in an 8-byte frame.
  EXPECT_THAT(bad_message_of(frame_of_words({0x7FFFFFFFull})), HasSubstr("invalid Cap'n Proto framing"));
}

TEST(MessagesTest, AmplifiedListIsABadMessage) {
  // A list of 2^26 zero-sized structs in a 4-word message: reading it must hit the
  // traversal limit instead of costing time.
  // Root: struct pointer, offset 0, 0 data words, 1 pointer.
  const uint64_t root = (uint64_t(0) << 2) | (uint64_t(0) << 32) | (uint64_t(1) << 48);
  // Its pointer: composite list at offset 0 of 0 words of content.
  const uint64_t list = 1 | (uint64_t(0) << 2) | (uint64_t(7) << 32) | (uint64_t(0) << 35);
  // Composite tag: element count 2^26 in the offset field, 0 data, 0 pointers; the
  // traversal limit is 2^25 words.
  const uint64_t tag = (uint64_t(1) << 26) << 2;
  zmq::message_t frame = frame_of_words({uint64_t(3) << 32, root, list, tag});
  bus::InboundMessage message(std::move(frame));
  EXPECT_THROW(bus::decode([&] {
                 auto any = message.root<capnp::AnyStruct>().getPointerSection()[0];
                 return any.getAs<capnp::AnyList>().size();
               }),
               bus::BadMessage);
}

TEST(MessagesTest, FloatListSentAsStructsWithPointersIsABadMessage) {
  // Cap'n Proto lets a reader see a struct list as a primitive list (schema evolution); a
  // float view over elements that carry pointers must fail, not read out of bounds.
  const BatchValues values(4);
  capnp::MallocMessageBuilder message;
  auto batch = message.initRoot<proto::ReplayRequest>().initInsert();
  values.write(batch);
  // observations is the batch's first pointer field: 12 structs of 1 data word, 1 pointer.
  capnp::AnyStruct::Builder(proto::TransitionBatch::Builder(batch)).getPointerSection()[0].initAsListOfAnyStruct(1, 1, 4 * kObsDim);
  bus::InboundMessage in(bus::to_frame(message));
  EXPECT_THROW(bus::decode([&] {
                 return wire::check_batch(in.root<proto::ReplayRequest>().getInsert(), kObsDim, kActionDim, 16);
               }),
               bus::BadMessage);
}

// ---- check_batch ---------------------------------------------------------------------

// A valid batch of n transitions in its own message, for check_batch to inspect after
// `spoil` changed it.
class CheckBatchTest : public ::testing::Test {
 protected:
  proto::TransitionBatch::Builder batch(uint32_t n = 6) {
    auto b = message_->initRoot<proto::TransitionBatch>();
    BatchValues(n).write(b);
    return b;
  }
  std::string check(uint32_t max_count = 16) {
    return wire::check_batch(message_->getRoot<proto::TransitionBatch>().asReader(), kObsDim, kActionDim,
                             max_count);
  }

  // Held by pointer: the builder's destructor may throw, a fixture's must not.
  std::unique_ptr<capnp::MallocMessageBuilder> message_ = std::make_unique<capnp::MallocMessageBuilder>();
};

TEST_F(CheckBatchTest, AcceptsAValidBatch) {
  batch();
  EXPECT_EQ(check(), "");
}

TEST_F(CheckBatchTest, AcceptsActionsAtBothEndsOfTheRange) {
  auto b = batch();
  wire::floats(b.getActions())[0] = -1.0f;
  wire::floats(b.getActions())[1] = 1.0f;
  EXPECT_EQ(check(), "");
}

TEST_F(CheckBatchTest, ReportsAWrongObservationDimension) {
  batch().setObsDim(4);
  EXPECT_EQ(check(), "obsDim 4 does not match this table's 3");
}

TEST_F(CheckBatchTest, ReportsAWrongActionDimension) {
  batch().setActionDim(1);
  EXPECT_EQ(check(), "actionDim 1 does not match this table's 2");
}

TEST_F(CheckBatchTest, ReportsAWrongObservationsLength) {
  batch(6).initObservations(17);
  EXPECT_EQ(check(), "observations has 17 values, expected 18");
}

TEST_F(CheckBatchTest, ReportsAWrongNextObservationsLength) {
  batch(6).initNextObservations(19);
  EXPECT_EQ(check(), "nextObservations has 19 values, expected 18");
}

TEST_F(CheckBatchTest, ReportsAWrongActionsLength) {
  batch(6).initActions(6);
  EXPECT_EQ(check(), "actions has 6 values, expected 12");
}

TEST_F(CheckBatchTest, ReportsWrongPerTransitionLengths) {
  batch(6).initRewards(5);
  EXPECT_EQ(check(), "rewards has 5 values, expected 6");
  batch(6).initDiscounts(0);
  EXPECT_EQ(check(), "discounts has 0 values, expected 6");
  batch(6).initTerminated(7);
  EXPECT_EQ(check(), "terminated has 7 values, expected 6");
  batch(6).initTruncated(1);
  EXPECT_EQ(check(), "truncated has 1 values, expected 6");
}

TEST_F(CheckBatchTest, ReportsACountLargerThanTheArrays) {
  batch(6).setCount(7);
  EXPECT_EQ(check(), "observations has 18 values, expected 21");
}

TEST_F(CheckBatchTest, ReportsNaNNamingTheFieldAndIndex) {
  wire::floats(batch().getObservations())[4] = std::numeric_limits<float>::quiet_NaN();
  EXPECT_EQ(check(), "observations[4] is not finite (NaN or Inf)");
}

TEST_F(CheckBatchTest, ReportsInfinityNamingTheFieldAndIndex) {
  wire::floats(batch().getRewards())[1] = std::numeric_limits<float>::infinity();
  EXPECT_EQ(check(), "rewards[1] is not finite (NaN or Inf)");
  batch();
  wire::floats(message_->getRoot<proto::TransitionBatch>().getNextObservations())[17] =
      -std::numeric_limits<float>::infinity();
  EXPECT_EQ(check(), "nextObservations[17] is not finite (NaN or Inf)");
}

TEST_F(CheckBatchTest, ReportsNonFiniteActionsAndDiscounts) {
  wire::floats(batch().getActions())[3] = std::numeric_limits<float>::quiet_NaN();
  EXPECT_EQ(check(), "actions[3] is not finite (NaN or Inf)");  // not "outside [-1, 1]"
  wire::floats(batch().getDiscounts())[0] = std::numeric_limits<float>::quiet_NaN();
  EXPECT_EQ(check(), "discounts[0] is not finite (NaN or Inf)");
}

TEST_F(CheckBatchTest, ReportsAnActionOutsideTheNormalisedRange) {
  wire::floats(batch().getActions())[3] = 1.5f;
  EXPECT_THAT(check(), AllOf(HasSubstr("actions[3] = 1.5"), HasSubstr("outside the normalised range [-1, 1]")));
  wire::floats(batch().getActions())[0] = -1.0001f;
  EXPECT_THAT(check(), HasSubstr("actions[0] = -1.0001"));
}

TEST_F(CheckBatchTest, ReportsADiscountOutsideZeroToOne) {
  wire::floats(batch().getDiscounts())[1] = 1.25f;
  EXPECT_THAT(check(), AllOf(HasSubstr("discounts[1] = 1.25"), HasSubstr("outside [0, 1]")));
  wire::floats(batch().getDiscounts())[0] = -0.5f;
  EXPECT_THAT(check(), HasSubstr("discounts[0] = -0.5"));
}

TEST_F(CheckBatchTest, ReportsATerminatedTransitionWithNonzeroDiscount) {
  auto b = batch();
  ASSERT_TRUE(b.getTerminated()[2]);       // transition 2 is terminated, discount 0
  wire::floats(b.getDiscounts())[2] = 0.99f;
  EXPECT_THAT(check(), AllOf(HasSubstr("transition 2 is terminated"), HasSubstr("(must be 0)")));
}

TEST_F(CheckBatchTest, ReportsAnEmptyBatch) {
  batch(0);
  EXPECT_EQ(check(), "count is 0, expected at least 1 transition");
}

TEST_F(CheckBatchTest, ReportsACountAboveTheLimit) {
  batch(9);
  EXPECT_EQ(check(/*max_count=*/8), "count 9 exceeds the limit of 8 transitions per batch");
  EXPECT_EQ(check(/*max_count=*/9), "");  // the limit itself is allowed
}

TEST_F(CheckBatchTest, ReportsAHugeCountWithoutReadingTheArrays) {
  batch(2).setCount(std::numeric_limits<uint32_t>::max());
  EXPECT_THAT(check(), HasSubstr("exceeds the limit of 16"));
}

}  // namespace
}  // namespace polyak
