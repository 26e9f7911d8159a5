#include "deploy/progress.h"

#include "common/csv.h"

#include <cmath>
#include <cstdio>
#include <sstream>
#include <stdexcept>
#include <vector>

namespace polyak::deploy {
namespace {

constexpr double kRateWindowS = 30;  // the ETA's rate: env steps over the last 30 s


// The number in a CSV cell, or nothing for a header or damaged cell.
std::optional<double> number(const std::vector<std::string>& f, size_t i) {
  if (i >= f.size()) return std::nullopt;
  return parse_finite_double(trim_csv_cell(f[i]));
}

std::string duration(double s) {
  const auto t = static_cast<long long>(std::llround(s));
  char buf[32];
  if (t >= 3600) {
    std::snprintf(buf, sizeof buf, "%lldh%02lldm", t / 3600, t / 60 % 60);
  } else if (t >= 60) {
    std::snprintf(buf, sizeof buf, "%lldm%02llds", t / 60, t % 60);
  } else {
    std::snprintf(buf, sizeof buf, "%llds", t);
  }
  return buf;
}

}  // namespace

ProgressMode parse_progress_mode(const std::string& text) {
  if (text == "auto") return ProgressMode::kAuto;
  if (text == "always") return ProgressMode::kAlways;
  if (text == "never") return ProgressMode::kNever;
  throw std::invalid_argument("--progress: \"" + text + "\" is not one of auto, always, never");
}

std::string status_line(const ProgressState& s) {
  std::ostringstream os;
  os.setf(std::ios::fixed);
  os.precision(0);
  os << "env steps " << s.env_steps << "/" << s.total_env_steps;
  if (s.total_env_steps > 0) os << " " << std::floor(100.0 * double(s.env_steps) / double(s.total_env_steps)) << "%";
  os << "  " << s.env_steps_per_s << " steps/s  " << s.updates_per_s << " updates/s  replay " << s.replay_size;
  if (s.replay_capacity > 0) os << "/" << s.replay_capacity;
  if (s.actor_version) os << "  lag " << std::max<int64_t>(0, s.learner_version - *s.actor_version);
  os.precision(1);
  if (s.eval_return) os << "  eval " << *s.eval_return;
  if (s.eta_s) os << "  ETA " << duration(*s.eta_s);
  return os.str();
}

Progress::Progress(ProgressMode mode, bool terminal, std::ostream& out, int64_t total_env_steps,
                   int64_t replay_capacity)
    : mode_(mode), terminal_(terminal), out_(out) {
  state_.total_env_steps = total_env_steps;
  state_.replay_capacity = replay_capacity;
}

bool Progress::status_on_terminal() const {
  return mode_ == ProgressMode::kAlways || (mode_ == ProgressMode::kAuto && terminal_);
}

void Progress::metrics_row(const std::string& csv_line) {
  const auto f = split_csv_line(csv_line);
  const auto wall = number(f, 0), steps = number(f, 1), updates = number(f, 2), ups = number(f, 3),
             sps = number(f, 4), replay = number(f, 8), version = number(f, 10);
  if (!wall || !steps || !updates || !ups || !sps || !replay) return;  // the header
  state_.wall_s = *wall;
  state_.env_steps = static_cast<int64_t>(*steps);
  state_.updates = static_cast<int64_t>(*updates);
  state_.updates_per_s = *ups;
  state_.env_steps_per_s = *sps;
  state_.replay_size = static_cast<int64_t>(*replay);
  if (version) state_.learner_version = static_cast<int64_t>(*version);
  recent_.emplace_back(*wall, state_.env_steps);
  while (recent_.size() > 2 && recent_.front().first < *wall - kRateWindowS) recent_.pop_front();
  const auto& [w0, s0] = recent_.front();
  if (*wall > w0 && state_.env_steps > s0) {
    const double rate = double(state_.env_steps - s0) / (*wall - w0);
    state_.eta_s = std::max(0.0, double(state_.total_env_steps - state_.env_steps) / rate);
  }
}

void Progress::episode_row(const std::string& csv_line) {
  if (const auto v = number(split_csv_line(csv_line), 4)) state_.actor_version = static_cast<int64_t>(*v);
}

void Progress::eval_row(const std::string& csv_line) {
  if (const auto r = number(split_csv_line(csv_line), 4)) state_.eval_return = *r;
}

void Progress::line(const std::string& text) {
  if (drawn_) out_ << "\r\x1b[K";
  out_ << text << "\n";
  if (drawn_) out_ << status_line(state_);
  out_.flush();
}

void Progress::tick(double now_s, double log_every_s) {
  if (mode_ == ProgressMode::kNever || state_.wall_s <= 0) return;
  if (status_on_terminal()) {
    if (now_s - last_draw_ < 0.25) return;
    out_ << "\r\x1b[K" << status_line(state_);
    drawn_ = true;
  } else {
    if (now_s - last_draw_ < log_every_s) return;
    out_ << "train " << status_line(state_) << "\n";
  }
  out_.flush();
  last_draw_ = now_s;
}

void Progress::finish() {
  if (drawn_) out_ << "\r\x1b[K";
  drawn_ = false;
  out_.flush();
}

}  // namespace polyak::deploy
