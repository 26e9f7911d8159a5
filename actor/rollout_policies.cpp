#include "actor/rollout_policies.h"

#include <fcntl.h>
#include <poll.h>
#include <pthread.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <charconv>
#include <climits>
#include <cmath>
#include <cstring>
#include <fstream>
#include <stdexcept>
#include <system_error>
#include <thread>

#include "common/csv.h"

namespace polyak {
namespace {

// At most this much of an offending line goes into an error message.
std::string excerpt(std::string_view line) {
  constexpr std::size_t kMax = 120;
  return line.size() <= kMax ? std::string(line) : std::string(line.substr(0, kMax)) + "...";
}

void check_span(const char* who, const char* what, std::size_t got, std::size_t expected) {
  if (got != expected) {
    throw std::invalid_argument(std::string(who) + ": " + what + " has " + std::to_string(got) +
                                " values, expected " + std::to_string(expected));
  }
}

// Reads `in` as a header row and rows of `dim` numbers into a row-major vector.
std::vector<float> read_actions_csv(std::istream& in, std::size_t dim, const std::string& source) {
  CsvReader reader(in, "actions file '" + source + "'");
  const auto error = [&](const std::string& what) {
    return std::runtime_error(reader.source() + " line " + std::to_string(reader.line_number()) + ": " + what);
  };
  std::vector<std::string_view> cells;
  if (!reader.next_row(cells)) {
    throw std::runtime_error(reader.source() + " is empty; expected a header row such as 'action_0'");
  }
  if (cells.size() != dim) {
    throw error("the header has " + std::to_string(cells.size()) + " columns, expected " + std::to_string(dim) +
                " (the environment's action size)");
  }
  if (std::ranges::all_of(cells, [](std::string_view cell) { return parse_finite_float(cell).has_value(); })) {
    throw error("expected a header row such as 'action_0' before the actions, got '" + excerpt(reader.line()) + "'");
  }

  std::vector<float> actions;
  while (reader.next_row(cells)) {
    if (cells.size() != dim) {
      throw error("has " + std::to_string(cells.size()) + " values, expected " + std::to_string(dim));
    }
    for (const std::string_view cell : cells) {
      const auto value = parse_finite_float(cell);
      if (!value) throw error("'" + excerpt(cell) + "' is not a finite number");
      actions.push_back(*value);
    }
  }
  return actions;
}

}  // namespace

// ---------------------------------------------------------------------------------------
// ActionsFilePolicy

ActionsFilePolicy::ActionsFilePolicy(std::istream& in, int action_dim, std::string source)
    : source_(std::move(source)), action_dim_(static_cast<std::size_t>(action_dim)) {
  if (action_dim < 1) throw std::invalid_argument("ActionsFilePolicy: action_dim must be >= 1");
  actions_ = read_actions_csv(in, action_dim_, source_);
}

ActionsFilePolicy::ActionsFilePolicy(const std::string& path, int action_dim)
    : source_(path), action_dim_(static_cast<std::size_t>(action_dim)) {
  if (action_dim < 1) throw std::invalid_argument("ActionsFilePolicy: action_dim must be >= 1");
  std::ifstream file(path);
  if (!file) {
    throw std::runtime_error("cannot open actions file '" + path + "': " + std::strerror(errno));
  }
  actions_ = read_actions_csv(file, action_dim_, source_);
}

void ActionsFilePolicy::act(std::span<const float> obs, std::span<float> action) {
  check_span("ActionsFilePolicy", "action", action.size(), action_dim_);
  if (next_ >= actions_total()) {
    throw std::runtime_error("actions file '" + source_ + "' ran out after " +
                             std::to_string(actions_total()) + " actions");
  }
  std::copy_n(actions_.begin() + static_cast<std::ptrdiff_t>(next_ * action_dim_), action_dim_,
              action.begin());
  ++next_;
}

// ---------------------------------------------------------------------------------------
// RandomPolicy

RandomPolicy::RandomPolicy(const Space& action_space, Rng rng)
    : action_space_(action_space), rng_(std::move(rng)) {
  if (action_space_.is_discrete()) return;  // uniform over [0, n)
  for (int i = 0; i < action_space_.size(); ++i) {
    const float lo = action_space_.low[i];
    const float hi = action_space_.high[i];
    if (!(std::isfinite(lo) && std::isfinite(hi) && lo <= hi)) {
      throw std::invalid_argument("RandomPolicy: action bounds of dimension " +
                                  std::to_string(i) + " must be finite with low <= high");
    }
  }
}

void RandomPolicy::act(std::span<const float> obs, std::span<float> action) {
  check_span("RandomPolicy", "action", action.size(),
             static_cast<std::size_t>(action_space_.size()));
  if (action_space_.is_discrete()) {
    const int n = action_space_.discrete_n;
    action[0] = static_cast<float>(std::min(static_cast<int>(rng_.uniform(0, n)), n - 1));
    return;
  }
  for (std::size_t i = 0; i < action.size(); ++i) {
    action[i] = static_cast<float>(rng_.uniform(action_space_.low[i], action_space_.high[i]));
  }
}

// ---------------------------------------------------------------------------------------
// CommandPolicy

namespace {

constexpr std::size_t kMaxReplyBytes = 64 * 1024;  // a longer answer line is refused
constexpr std::size_t kReadChunk = 4096;

// Blocks SIGPIPE in the calling thread while it lives. The kernel sends the SIGPIPE of a
// write to a broken pipe to the writing thread, so while blocked it stays pending and
// consume() takes it, unless one was already pending before (it is someone else's). Nothing
// process-wide changes, so other threads and other code keep their own SIGPIPE handling.
class SigpipeBlock {
 public:
  SigpipeBlock() {
    sigemptyset(&sigpipe_);
    sigaddset(&sigpipe_, SIGPIPE);
    pthread_sigmask(SIG_BLOCK, &sigpipe_, &saved_);
    sigset_t pending;
    sigemptyset(&pending);
    sigpending(&pending);
    was_pending_ = sigismember(&pending, SIGPIPE) == 1;
  }
  ~SigpipeBlock() { pthread_sigmask(SIG_SETMASK, &saved_, nullptr); }
  SigpipeBlock(const SigpipeBlock&) = delete;
  SigpipeBlock& operator=(const SigpipeBlock&) = delete;

  // Call after a write failed with EPIPE.
  void consume() {
    if (was_pending_) return;
    const timespec zero{0, 0};
    while (sigtimedwait(&sigpipe_, nullptr, &zero) < 0 && errno == EINTR) {
    }
  }

 private:
  sigset_t sigpipe_;
  sigset_t saved_;
  bool was_pending_ = false;
};

}  // namespace

CommandPolicy::CommandPolicy(std::string command, int obs_dim, int action_dim,
                             std::chrono::milliseconds reply_timeout)
    : command_(std::move(command)),
      obs_dim_(static_cast<std::size_t>(obs_dim)),
      action_dim_(static_cast<std::size_t>(action_dim)),
      reply_timeout_(reply_timeout) {
  if (obs_dim < 1 || action_dim < 1) {
    throw std::invalid_argument("CommandPolicy: obs_dim and action_dim must be >= 1");
  }
  out_line_.reserve(obs_dim_ * 32 + 8);
  in_buffer_.reserve(kMaxReplyBytes + kReadChunk);

  Subprocess::Options child;
  child.argv = {"/bin/sh", "-c", command_};
  child.pipe_stdin = true;
  child.pipe_stdout = true;
  child_ = Subprocess(std::move(child));
}

CommandPolicy::~CommandPolicy() {
  child_.close_stdin();  // end of input: a well-behaved controller exits now
  child_.close_stdout();
  if (reap(std::chrono::seconds(1))) return;
  child_.stop(std::chrono::seconds(1));  // SIGTERM, a second, SIGKILL; reaps
}

bool CommandPolicy::reap(std::chrono::milliseconds wait) { return child_.wait_for(wait); }

std::string CommandPolicy::exit_description(std::chrono::milliseconds wait) {
  if (!reap(wait)) return " (it is still running)";
  if (!child_.wait_status()) return "";
  const int status = *child_.wait_status();
  if (WIFEXITED(status)) return " (it exited with status " + std::to_string(WEXITSTATUS(status)) + ")";
  if (WIFSIGNALED(status)) {
    return " (it was killed by signal " + std::to_string(WTERMSIG(status)) + ", " +
           ::strsignal(WTERMSIG(status)) + ")";
  }
  return "";
}

void CommandPolicy::fail(const std::string& what) {
  failed_ = true;
  throw std::runtime_error("controller '" + excerpt(command_) + "' " + what);
}

void CommandPolicy::check_usable() const {
  if (failed_) {
    throw std::runtime_error("controller '" + excerpt(command_) + "' failed earlier");
  }
}

void CommandPolicy::write_all(std::string_view data) {
  SigpipeBlock block;
  while (!data.empty()) {
    const ssize_t n = ::write(child_.stdin_fd(), data.data(), data.size());
    if (n >= 0) {
      data.remove_prefix(static_cast<std::size_t>(n));
    } else if (errno == EPIPE) {
      block.consume();
      fail("stopped reading its input" + exit_description(std::chrono::milliseconds(500)));
    } else if (errno != EINTR) {
      fail(std::string("could not be written to: ") + std::strerror(errno));
    }
  }
}

std::string_view CommandPolicy::read_line() {
  in_buffer_.erase(0, consumed_);  // drop the previous line; keeps the capacity
  consumed_ = 0;
  const auto deadline = std::chrono::steady_clock::now() + reply_timeout_;
  std::size_t scanned = 0;
  for (;;) {
    const std::size_t newline = in_buffer_.find('\n', scanned);
    if (newline != std::string::npos) {
      consumed_ = newline + 1;
      return std::string_view(in_buffer_).substr(0, newline);
    }
    scanned = in_buffer_.size();
    if (in_buffer_.size() > kMaxReplyBytes) {
      fail("answered a line longer than " + std::to_string(kMaxReplyBytes) + " bytes");
    }
    const auto left = std::chrono::ceil<std::chrono::milliseconds>(
        deadline - std::chrono::steady_clock::now());
    if (left.count() <= 0) {
      fail("did not answer within " + std::to_string(reply_timeout_.count()) + " ms");
    }
    pollfd readable{child_.stdout_fd(), POLLIN, 0};
    const int ready = ::poll(&readable, 1, static_cast<int>(std::min<long long>(left.count(), INT_MAX)));
    if (ready < 0 && errno != EINTR) fail(std::string("poll failed: ") + std::strerror(errno));
    if (ready <= 0) continue;

    char chunk[kReadChunk];
    const ssize_t n = ::read(child_.stdout_fd(), chunk, sizeof chunk);
    if (n == 0) {
      fail("closed its output before answering" +
           exit_description(std::chrono::milliseconds(500)));
    }
    if (n < 0) {
      if (errno == EINTR || errno == EAGAIN) continue;
      fail(std::string("could not be read from: ") + std::strerror(errno));
    }
    in_buffer_.append(chunk, static_cast<std::size_t>(n));
  }
}

void CommandPolicy::begin_episode() {
  check_usable();
  write_all("reset\n");
}

void CommandPolicy::act(std::span<const float> obs, std::span<float> action) {
  check_usable();
  check_span("CommandPolicy", "observation", obs.size(), obs_dim_);
  check_span("CommandPolicy", "action", action.size(), action_dim_);

  out_line_.clear();
  for (std::size_t i = 0; i < obs.size(); ++i) {
    if (i > 0) out_line_ += ',';
    char text[32];
    const auto [end, ec] = std::to_chars(text, text + sizeof text, obs[i]);
    out_line_.append(text, end);
  }
  out_line_ += '\n';
  write_all(out_line_);

  const std::string_view line = trim_csv_cell(read_line());
  const std::size_t got = count_csv_cells(line);
  if (got != action_dim_) {
    fail("answered " + std::to_string(got) + " values, expected " + std::to_string(action_dim_) +
         ": '" + excerpt(line) + "'");
  }
  std::string_view rest = line;
  for (std::size_t i = 0; i < action_dim_; ++i) {
    const std::string_view field = next_csv_cell(rest);
    const auto value = parse_finite_float(field);
    if (!value) {
      fail("answered '" + excerpt(field) + "', which is not a finite number, in '" +
           excerpt(line) + "'");
    }
    action[i] = *value;
  }
}

}  // namespace polyak
