#include "replay/refusal_replies.h"

#include <gtest/gtest.h>

#include <string>

namespace polyak::replay {
namespace {

TEST(RefusalRepliesTest, APeerGetsItsBurstThenOneReplyPerRefillInterval) {
  RefusalReplies r(/*burst=*/3, /*per_s=*/2);
  for (int i = 0; i < 3; ++i) EXPECT_TRUE(r.admit("a", 10.0)) << i;
  EXPECT_FALSE(r.admit("a", 10.0));
  EXPECT_FALSE(r.admit("a", 10.4));  // 0.8 of a reply refilled: not yet
  EXPECT_TRUE(r.admit("a", 10.5));   // 1.0
  EXPECT_FALSE(r.admit("a", 10.5));
  EXPECT_EQ(r.unanswered(), 3u);
  // A long silence refills to the burst, never past it.
  for (int i = 0; i < 3; ++i) EXPECT_TRUE(r.admit("a", 100.0)) << i;
  EXPECT_FALSE(r.admit("a", 100.0));
}

TEST(RefusalRepliesTest, PeersHaveTheirOwnBudgets) {
  RefusalReplies r(/*burst=*/1, /*per_s=*/1);
  EXPECT_TRUE(r.admit("a", 0));
  EXPECT_FALSE(r.admit("a", 0));
  EXPECT_TRUE(r.admit("b", 0));
  // Routing ids are bytes: one with a zero byte is its own peer.
  EXPECT_TRUE(r.admit(std::string("a\0x", 3), 0));
  EXPECT_FALSE(r.admit("b", 0.5));
  EXPECT_EQ(r.peers(), 3u);
}

TEST(RefusalRepliesTest, MemoryIsBoundedByForgettingFullBucketsFirst) {
  RefusalReplies r(/*burst=*/2, /*per_s=*/1, /*max_peers=*/4);
  // "busy" keeps spending; three others spent one reply each at t = 0.
  EXPECT_TRUE(r.admit("busy", 0));
  EXPECT_TRUE(r.admit("busy", 0));
  for (const char* p : {"p1", "p2", "p3"}) EXPECT_TRUE(r.admit(p, 0));
  EXPECT_EQ(r.peers(), 4u);
  // At t = 1.5 the three are full again, "busy" is not (1.5 of 2): a new peer evicts the full ones.
  EXPECT_TRUE(r.admit("new", 1.5));
  EXPECT_EQ(r.peers(), 2u);
  EXPECT_TRUE(r.admit("busy", 1.5));   // kept its 1.5 ...
  EXPECT_FALSE(r.admit("busy", 1.5));  // ... so only one reply now, not a fresh burst
  // Four peers, none full: the next new one clears them all rather than grow.
  EXPECT_TRUE(r.admit("q1", 1.5));
  EXPECT_TRUE(r.admit("q2", 1.5));
  EXPECT_EQ(r.peers(), 4u);
  EXPECT_TRUE(r.admit("q3", 1.5));
  EXPECT_EQ(r.peers(), 1u);
}

}  // namespace
}  // namespace polyak::replay
