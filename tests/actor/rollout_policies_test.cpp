#include "actor/rollout_policies.h"

#include <gtest/gtest.h>
#include <signal.h>
#include <sys/wait.h>

#include <array>
#include <cerrno>
#include <chrono>
#include <sstream>
#include <stdexcept>
#include <string>
#include <thread>

namespace polyak {
namespace {

using namespace std::chrono_literals;

// Runs `f`, which must throw std::runtime_error, and returns its message.
template <typename F>
std::string runtime_error_of(F&& f) {
  try {
    f();
  } catch (const std::runtime_error& e) {
    return e.what();
  }
  ADD_FAILURE() << "expected std::runtime_error";
  return "";
}

bool contains(const std::string& text, const std::string& part) {
  return text.find(part) != std::string::npos;
}

// ---------------------------------------------------------------------------------------
// ActionsFilePolicy

TEST(ActionsFilePolicyTest, ReplaysRowsInOrderAcrossEpisodes) {
  std::istringstream in("action_0,action_1\n1,2\r\n3, 4\n\n5,-6e-1\n\n");
  ActionsFilePolicy policy(in, 2, "inline");
  EXPECT_EQ(policy.actions_total(), 3u);
  const std::array<float, 1> obs{};
  std::array<float, 2> action{};
  policy.begin_episode();
  policy.act(obs, action);
  EXPECT_EQ(action, (std::array<float, 2>{1, 2}));
  policy.act(obs, action);
  EXPECT_EQ(action, (std::array<float, 2>{3, 4}));
  policy.begin_episode();  // the file is not restarted
  policy.act(obs, action);
  EXPECT_EQ(action, (std::array<float, 2>{5, -0.6f}));
  EXPECT_EQ(policy.actions_used(), 3u);
}

TEST(ActionsFilePolicyTest, SaysWhenItRunsOut) {
  std::istringstream in("action_0\n0.25\n");
  ActionsFilePolicy policy(in, 1, "short.csv");
  const std::array<float, 3> obs{};
  std::array<float, 1> action{};
  policy.act(obs, action);
  EXPECT_EQ(runtime_error_of([&] { policy.act(obs, action); }),
            "actions file 'short.csv' ran out after 1 actions");
}

TEST(ActionsFilePolicyTest, ReadsTheReferenceActionsExactly) {
  ActionsFilePolicy policy(std::string(POLYAK_TEST_DATA_DIR) + "/Pendulum-v1_actions.csv", 1);
  EXPECT_EQ(policy.actions_total(), 200u);
  const std::array<float, 3> obs{};
  std::array<float, 1> action{};
  policy.act(obs, action);
  EXPECT_EQ(action[0], 0.72940742969512939f);
}

TEST(ActionsFilePolicyTest, RefusesAHeaderWithTheWrongColumnCount) {
  std::istringstream in("action_0,action_1\n1,2\n");
  const std::string what = runtime_error_of([&] { ActionsFilePolicy(in, 1, "two.csv"); });
  EXPECT_EQ(what,
            "actions file 'two.csv' line 1: the header has 2 columns, expected 1 (the "
            "environment's action size)");
}

TEST(ActionsFilePolicyTest, RefusesARowWithTheWrongColumnCount) {
  std::istringstream in("action_0\n1\n1,2\n");
  EXPECT_EQ(runtime_error_of([&] { ActionsFilePolicy(in, 1, "bad.csv"); }),
            "actions file 'bad.csv' line 3: has 2 values, expected 1");
}

TEST(ActionsFilePolicyTest, RefusesValuesThatAreNotNumbers) {
  std::istringstream in("action_0\n0.1\nfast\n");
  EXPECT_EQ(runtime_error_of([&] { ActionsFilePolicy(in, 1, "bad.csv"); }),
            "actions file 'bad.csv' line 3: 'fast' is not a finite number");
  std::istringstream nan("action_0\nnan\n");
  EXPECT_TRUE(contains(runtime_error_of([&] { ActionsFilePolicy(nan, 1, "nan.csv"); }),
                       "'nan' is not a finite number"));
}

TEST(ActionsFilePolicyTest, RefusesAFileWithoutHeader) {
  std::istringstream in("0.5\n0.7\n");
  EXPECT_TRUE(contains(runtime_error_of([&] { ActionsFilePolicy(in, 1, "raw.csv"); }),
                       "expected a header row"));
  std::istringstream empty("");
  EXPECT_TRUE(contains(runtime_error_of([&] { ActionsFilePolicy(empty, 1, "empty.csv"); }),
                       "is empty"));
}

TEST(ActionsFilePolicyTest, SaysWhenTheFileCannotBeOpened) {
  EXPECT_TRUE(contains(runtime_error_of([] { ActionsFilePolicy("/nonexistent/a.csv", 1); }),
                       "cannot open actions file '/nonexistent/a.csv'"));
}

// ---------------------------------------------------------------------------------------
// RandomPolicy

TEST(RandomPolicyTest, CoversTheActionBoxAndStaysInside) {
  const Space box{{-2.0f, 0.0f}, {2.0f, 1.0f}};
  RandomPolicy policy(box, Rng(1));
  const std::array<float, 1> obs{};
  std::array<float, 2> action{};
  std::array<float, 2> lo{10, 10}, hi{-10, -10};
  for (int i = 0; i < 10'000; ++i) {
    policy.act(obs, action);
    for (int d = 0; d < 2; ++d) {
      ASSERT_GE(action[d], box.low[d]);
      ASSERT_LE(action[d], box.high[d]);
      lo[d] = std::min(lo[d], action[d]);
      hi[d] = std::max(hi[d], action[d]);
    }
  }
  EXPECT_LT(lo[0], -1.99f);
  EXPECT_GT(hi[0], 1.99f);
  EXPECT_LT(lo[1], 0.01f);
  EXPECT_GT(hi[1], 0.99f);
}

TEST(RandomPolicyTest, SameSeedGivesSameActions) {
  const Space box{{-1.0f}, {1.0f}};
  RandomPolicy a(box, Rng(5));
  RandomPolicy b(box, Rng(5));
  const std::array<float, 1> obs{};
  std::array<float, 1> xa{}, xb{};
  for (int i = 0; i < 10; ++i) {
    a.act(obs, xa);
    b.act(obs, xb);
    EXPECT_EQ(xa, xb);
  }
}

TEST(RandomPolicyTest, RefusesUnboundedActionSpaces) {
  const Space box{{-INFINITY}, {1.0f}};
  EXPECT_THROW(RandomPolicy(box, Rng(1)), std::invalid_argument);
}

// ---------------------------------------------------------------------------------------
// CommandPolicy

TEST(CommandPolicyTest, ConstantControllerAnswersEveryObservation) {
  CommandPolicy policy("while read -r line; do [ \"$line\" = reset ] || echo 0.5; done", 3, 1);
  const std::array<float, 3> obs{0.1f, 0.2f, 0.3f};
  std::array<float, 1> action{};
  for (int episode = 0; episode < 2; ++episode) {
    policy.begin_episode();
    for (int t = 0; t < 50; ++t) {
      action[0] = 0;
      policy.act(obs, action);
      ASSERT_EQ(action[0], 0.5f);
    }
  }
}

TEST(CommandPolicyTest, ControllerReadsTheObservationLine) {
  // Answers the first two observation values swapped, as text.
  CommandPolicy policy(
      "while IFS=, read -r a b c; do [ \"$a\" = reset ] || echo \"$b,$a\"; done", 3, 2);
  policy.begin_episode();
  const std::array<float, 3> obs{0.1f, -1.5f, 3e-3f};
  std::array<float, 2> action{};
  policy.act(obs, action);
  EXPECT_EQ(action[0], -1.5f);
  EXPECT_EQ(action[1], 0.1f);  // written in a form that reads back as the same float
}

TEST(CommandPolicyTest, ControllerIsToldOfEveryEpisodeStart) {
  // Answers the number of `reset` lines seen so far.
  CommandPolicy policy(
      "n=0; while read -r line; do if [ \"$line\" = reset ]; then n=$((n+1)); else echo $n; fi; "
      "done",
      1, 1);
  const std::array<float, 1> obs{0.0f};
  std::array<float, 1> action{};
  policy.begin_episode();
  policy.act(obs, action);
  EXPECT_EQ(action[0], 1.0f);
  policy.act(obs, action);
  EXPECT_EQ(action[0], 1.0f);
  policy.begin_episode();
  policy.act(obs, action);
  EXPECT_EQ(action[0], 2.0f);
}

TEST(CommandPolicyTest, ControllerThatExitsImmediatelyIsAClearError) {
  CommandPolicy policy("exit 3", 1, 1);
  const std::array<float, 1> obs{0.0f};
  std::array<float, 1> action{};
  const std::string what = runtime_error_of([&] {
    policy.begin_episode();
    policy.act(obs, action);
  });
  // Depending on timing the child is found gone when writing or when reading.
  EXPECT_TRUE(contains(what, "controller 'exit 3' ")) << what;
  EXPECT_TRUE(contains(what, "(it exited with status 3)")) << what;
  EXPECT_EQ(policy.pid(), -1);  // reaped
}

TEST(CommandPolicyTest, WrongNumberOfValuesNamesExpectedAndGot) {
  CommandPolicy policy("while read -r line; do [ \"$line\" = reset ] || echo 1,2; done", 1, 1);
  const std::array<float, 1> obs{0.0f};
  std::array<float, 1> action{};
  policy.begin_episode();
  EXPECT_EQ(runtime_error_of([&] { policy.act(obs, action); }),
            "controller 'while read -r line; do [ \"$line\" = reset ] || echo 1,2; done' answered "
            "2 values, expected 1: '1,2'");
}

TEST(CommandPolicyTest, EmptyAnswerIsZeroValues) {
  CommandPolicy policy("while read -r line; do [ \"$line\" = reset ] || echo; done", 1, 2);
  const std::array<float, 1> obs{0.0f};
  std::array<float, 2> action{};
  policy.begin_episode();
  EXPECT_TRUE(contains(runtime_error_of([&] { policy.act(obs, action); }),
                       "answered 0 values, expected 2"));
}

TEST(CommandPolicyTest, NonNumericAnswerIsAnError) {
  CommandPolicy policy("while read -r line; do [ \"$line\" = reset ] || echo 0.1,left; done", 1, 2);
  const std::array<float, 1> obs{0.0f};
  std::array<float, 2> action{};
  policy.begin_episode();
  const std::string what = runtime_error_of([&] { policy.act(obs, action); });
  EXPECT_TRUE(contains(what, "answered 'left', which is not a finite number, in '0.1,left'"))
      << what;
  // Once failed, the policy stays failed.
  EXPECT_TRUE(contains(runtime_error_of([&] { policy.act(obs, action); }), "failed earlier"));
}

TEST(CommandPolicyTest, SilentControllerTimesOutAndIsStoppedOnDestruction) {
  const auto start = std::chrono::steady_clock::now();
  pid_t pid = -1;
  {
    CommandPolicy policy("sleep 30", 1, 1, 200ms);
    pid = policy.pid();
    const std::array<float, 1> obs{0.0f};
    std::array<float, 1> action{};
    policy.begin_episode();
    EXPECT_EQ(runtime_error_of([&] { policy.act(obs, action); }),
              "controller 'sleep 30' did not answer within 200 ms");
  }  // sleep ignores the end of its input: SIGTERM after one second
  EXPECT_LT(std::chrono::steady_clock::now() - start, 5s);
  ASSERT_GT(pid, 0);
  EXPECT_EQ(::waitpid(pid, nullptr, WNOHANG), -1);  // already reaped
  EXPECT_EQ(errno, ECHILD);
}

TEST(CommandPolicyTest, ControllerThatClosesItsInputIsAnErrorNotASigpipe) {
  // Closes stdin and stays alive: writes fail with EPIPE, which would raise SIGPIPE and kill
  // this test process if it were not blocked and consumed.
  CommandPolicy policy("exec 0<&-; exec sleep 30", 1, 1);
  std::string what;
  for (int attempt = 0; attempt < 500 && what.empty(); ++attempt) {
    try {
      policy.begin_episode();  // succeeds while the child has not closed its stdin yet
      std::this_thread::sleep_for(10ms);
    } catch (const std::runtime_error& e) {
      what = e.what();
    }
  }
  EXPECT_TRUE(contains(what, "stopped reading its input (it is still running)")) << what;
  sigset_t pending, mask;
  sigpending(&pending);
  EXPECT_FALSE(sigismember(&pending, SIGPIPE));  // consumed
  pthread_sigmask(SIG_SETMASK, nullptr, &mask);
  EXPECT_FALSE(sigismember(&mask, SIGPIPE));  // and unblocked again
}

TEST(CommandPolicyTest, DestructionReapsAWellBehavedController) {
  pid_t pid = -1;
  const auto start = std::chrono::steady_clock::now();
  {
    CommandPolicy policy("cat > /dev/null", 1, 1);
    pid = policy.pid();
  }
  EXPECT_LT(std::chrono::steady_clock::now() - start, 900ms);  // exited on end of input
  EXPECT_EQ(::waitpid(pid, nullptr, WNOHANG), -1);
  EXPECT_EQ(errno, ECHILD);
}

}  // namespace
}  // namespace polyak
