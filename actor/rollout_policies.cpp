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

namespace polyak {
namespace {

std::string_view trim(std::string_view s) {
  const auto is_space = [](char c) { return c == ' ' || c == '\t' || c == '\r'; };
  while (!s.empty() && is_space(s.front())) s.remove_prefix(1);
  while (!s.empty() && is_space(s.back())) s.remove_suffix(1);
  return s;
}

// Number of comma-separated fields; an empty (or blank) line has none.
std::size_t count_fields(std::string_view line) {
  if (trim(line).empty()) return 0;
  return static_cast<std::size_t>(std::count(line.begin(), line.end(), ',')) + 1;
}

// Splits off the next comma-separated field of `rest`, trimmed.
std::string_view next_field(std::string_view& rest) {
  const std::size_t comma = rest.find(',');
  const std::string_view field = rest.substr(0, comma);
  rest = comma == std::string_view::npos ? std::string_view() : rest.substr(comma + 1);
  return trim(field);
}

// A finite float in decimal making up the whole field (a leading '+' is allowed).
bool parse_finite_float(std::string_view text, float& value) {
  if (text.size() > 1 && text[0] == '+' && text[1] != '-') text.remove_prefix(1);
  if (text.empty()) return false;
  const char* end = text.data() + text.size();
  const auto [ptr, ec] = std::from_chars(text.data(), end, value);
  return ec == std::errc() && ptr == end && std::isfinite(value);
}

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
  const auto error = [&](std::size_t line_number, const std::string& what) {
    return std::runtime_error("actions file '" + source + "' line " +
                              std::to_string(line_number) + ": " + what);
  };
  std::string line;
  if (!std::getline(in, line)) {
    throw std::runtime_error("actions file '" + source +
                             "' is empty; expected a header row such as 'action_0'");
  }
  const std::size_t header_columns = count_fields(line);
  if (header_columns != dim) {
    throw error(1, "the header has " + std::to_string(header_columns) + " columns, expected " +
                       std::to_string(dim) + " (the environment's action size)");
  }
  bool header_is_numbers = true;
  std::string_view rest = line;
  for (std::size_t i = 0; i < dim; ++i) {
    float ignored;
    header_is_numbers = header_is_numbers && parse_finite_float(next_field(rest), ignored);
  }
  if (header_is_numbers) {
    throw error(1, "expected a header row such as 'action_0' before the actions, got '" +
                       excerpt(line) + "'");
  }

  std::vector<float> actions;
  for (std::size_t line_number = 2; std::getline(in, line); ++line_number) {
    const std::size_t columns = count_fields(line);
    if (columns == 0) continue;  // blank lines, e.g. at the end
    if (columns != dim) {
      throw error(line_number, "has " + std::to_string(columns) + " values, expected " +
                                   std::to_string(dim));
    }
    rest = line;
    for (std::size_t i = 0; i < dim; ++i) {
      const std::string_view field = next_field(rest);
      float value;
      if (!parse_finite_float(field, value)) {
        throw error(line_number, "'" + excerpt(field) + "' is not a finite number");
      }
      actions.push_back(value);
    }
  }
  if (in.bad()) throw std::runtime_error("actions file '" + source + "': read error");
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

RandomPolicy::RandomPolicy(const Box& action_space, Rng rng)
    : action_space_(action_space), rng_(std::move(rng)) {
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

  const std::string_view line = trim(read_line());
  const std::size_t got = count_fields(line);
  if (got != action_dim_) {
    fail("answered " + std::to_string(got) + " values, expected " + std::to_string(action_dim_) +
         ": '" + excerpt(line) + "'");
  }
  std::string_view rest = line;
  for (std::size_t i = 0; i < action_dim_; ++i) {
    const std::string_view field = next_field(rest);
    if (!parse_finite_float(field, action[i])) {
      fail("answered '" + excerpt(field) + "', which is not a finite number, in '" +
           excerpt(line) + "'");
    }
  }
}

}  // namespace polyak
