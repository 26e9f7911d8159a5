// The status line of `polyak train`: figures from the CSV rows, the ETA from the recent
// rate, and what each --progress mode prints.
#include "deploy/progress.h"

#include <gtest/gtest.h>

#include <sstream>
#include <stdexcept>

namespace polyak::deploy {
namespace {

const char* kMetricsHeader =
    "wall_s,env_steps,updates,updates_per_s,env_steps_per_s,critic_loss,actor_loss,q_mean,replay_size,sample_wait_frac,policy_version";

TEST(ProgressTest, StatusLineShowsTheNewestFiguresAndTheEtaAtTheRecentRate) {
  std::ostringstream out;
  Progress p(ProgressMode::kAlways, false, out, 20000, 200000);
  p.metrics_row(kMetricsHeader);  // ignored
  p.metrics_row("10,10000,0,0,1000,0,0,0,10000,0.9,0");
  // 2000 steps in the next 10 s: 200 steps/s, 8000 steps left -> 40 s.
  p.metrics_row("20,12000,500,50,200,1.5,2.5,-3,12000,0.01,50");
  p.episode_row("actor,env_steps,return,length,policy_version,wall_s");
  p.episode_row("1,12000,-150.5,200,47,19.5");
  p.eval_row("env_steps,updates,wall_s,policy_version,return_mean,return_std,episodes");
  p.eval_row("12000,500,19,50,-180.25,20,10");
  EXPECT_EQ(status_line(p.state()),
            "env steps 12000/20000 60%  200 steps/s  50 updates/s  replay 12000/200000  lag 3  eval -180.2  ETA 40s");
}

TEST(ProgressTest, TheEtaRateForgetsWhatIsOlderThanThirtySeconds) {
  std::ostringstream out;
  Progress p(ProgressMode::kNever, false, out, 100000, 0);
  p.metrics_row("0,0,0,0,0,0,0,0,0,0,0");
  p.metrics_row("10,50000,0,0,5000,0,0,0,0,0,0");  // the fast random-action start
  for (int t = 20; t <= 60; t += 10) {
    p.metrics_row(std::to_string(t) + "," + std::to_string(50000 + (t - 10) * 100) + ",0,0,100,0,0,0,0,0,0");
  }
  // 60 s: 55000 steps; the window (30-60 s) runs at 100 steps/s: 45000 left -> 450 s.
  ASSERT_TRUE(p.state().eta_s.has_value());
  EXPECT_NEAR(*p.state().eta_s, 450.0, 1e-9);
  EXPECT_EQ(out.str(), "");  // kNever prints nothing
}

TEST(ProgressTest, OnATerminalTheLineIsRedrawnAndOtherLinesClearItFirst) {
  std::ostringstream out;
  Progress p(ProgressMode::kAuto, true, out, 100, 0);
  p.metrics_row("1,10,0,0,10,0,0,0,10,0,0");
  p.tick(100.0);
  p.line("eval  something");
  p.finish();
  const std::string s = out.str();
  EXPECT_EQ(s.rfind("\r\x1b[Kenv steps 10/100 10%", 0), 0u) << s;
  EXPECT_NE(s.find("\r\x1b[Keval  something\nenv steps 10/100"), std::string::npos) << s;
  EXPECT_EQ(s.substr(s.size() - 4), "\r\x1b[K");
}

TEST(ProgressTest, ElsewhereAPlainLineEveryFewSeconds) {
  std::ostringstream out;
  Progress p(ProgressMode::kAuto, false, out, 100, 0);
  p.metrics_row("1,10,0,0,10,0,0,0,10,0,0");
  p.tick(100.0);
  p.tick(102.0);  // within 5 s: nothing
  p.tick(105.5);
  EXPECT_EQ(out.str(), "train env steps 10/100 10%  10 steps/s  0 updates/s  replay 10\n"
                       "train env steps 10/100 10%  10 steps/s  0 updates/s  replay 10\n");
  EXPECT_EQ(out.str().find('\r'), std::string::npos);
}

TEST(ProgressTest, ModesParseAndAnythingElseIsRefusedNamingTheChoices) {
  EXPECT_EQ(parse_progress_mode("auto"), ProgressMode::kAuto);
  EXPECT_EQ(parse_progress_mode("always"), ProgressMode::kAlways);
  EXPECT_EQ(parse_progress_mode("never"), ProgressMode::kNever);
  try {
    parse_progress_mode("sometimes");
    FAIL() << "accepted";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("auto, always, never"), std::string::npos);
  }
}

}  // namespace
}  // namespace polyak::deploy
