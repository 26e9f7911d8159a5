#include "common/subprocess.h"

#include <fcntl.h>
#include <sched.h>
#include <signal.h>
#include <sys/prctl.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cerrno>
#include <cstdlib>
#include <cstring>
#include <stdexcept>
#include <system_error>
#include <thread>
#include <utility>

namespace polyak {
namespace {

constexpr auto kDefaultGrace = std::chrono::seconds(1);  // the destructor's SIGTERM grace
constexpr auto kKillWait = std::chrono::seconds(10);     // after SIGKILL, before giving up

// What the child reports through the close-on-exec pipe when it cannot exec.
enum class Step : int { kParentGone, kLog, kPipes, kKeepFds, kExec };
struct ChildFailure {
  Step step;
  int error;
};

const char* step_text(Step step) {
  switch (step) {
    case Step::kParentGone: return "set PR_SET_PDEATHSIG";
    case Step::kLog: return "open its log file";
    case Step::kPipes: return "connect its pipes";
    case Step::kKeepFds: return "keep its file descriptors";
    case Step::kExec: return "exec";
  }
  return "start";
}

// In the child: only async-signal-safe calls from here on.
[[noreturn]] void child_fail(int report_fd, Step step) {
  const ChildFailure failure{step, errno};
  const ssize_t ignored = ::write(report_fd, &failure, sizeof failure);
  (void)ignored;
  ::_exit(127);
}

// dup2 that also works when `fd` is already `target` (dup2 would then keep FD_CLOEXEC).
bool move_fd(int fd, int target) {
  if (fd == target) return ::fcntl(target, F_SETFD, 0) == 0;
  return ::dup2(fd, target) == target;
}

void close_fd(int& fd) {
  if (fd >= 0) ::close(fd);
  fd = -1;
}

// Everything the child needs, prepared before the fork (the child must not allocate).
struct ChildPlan {
  std::string path;
  std::vector<char*> argv;
  bool pin = false;
  cpu_set_t cpus;
  const char* log = nullptr;
  int stdin_read = -1;
  int stdout_write = -1;
  const std::vector<int>* keep_fds = nullptr;
  pid_t parent = -1;
  int report = -1;  // write end of the report pipe (close-on-exec)
};

[[noreturn]] void run_child(const ChildPlan& plan) {
  if (::prctl(PR_SET_PDEATHSIG, SIGKILL) != 0) child_fail(plan.report, Step::kParentGone);
  if (::getppid() != plan.parent) ::_exit(127);  // the parent died before prctl: nobody to serve
  ::setpgid(0, 0);
  struct sigaction default_action {};
  default_action.sa_handler = SIG_DFL;
  sigemptyset(&default_action.sa_mask);
  for (int sig : {SIGPIPE, SIGINT, SIGTERM}) ::sigaction(sig, &default_action, nullptr);
  sigset_t none;
  sigemptyset(&none);
  ::sigprocmask(SIG_SETMASK, &none, nullptr);
  if (plan.pin) ::sched_setaffinity(0, sizeof plan.cpus, &plan.cpus);  // best effort, never fatal
  if (plan.log != nullptr) {
    const int fd = ::open(plan.log, O_WRONLY | O_CREAT | O_APPEND | O_CLOEXEC, 0644);
    if (fd < 0 || !move_fd(fd, STDOUT_FILENO) || !move_fd(fd, STDERR_FILENO)) child_fail(plan.report, Step::kLog);
  }
  if (plan.stdin_read >= 0 && !move_fd(plan.stdin_read, STDIN_FILENO)) child_fail(plan.report, Step::kPipes);
  if (plan.stdout_write >= 0 && !move_fd(plan.stdout_write, STDOUT_FILENO)) child_fail(plan.report, Step::kPipes);
  for (int fd : *plan.keep_fds) {
    if (::fcntl(fd, F_SETFD, 0) != 0) child_fail(plan.report, Step::kKeepFds);
  }
  ::execv(plan.path.c_str(), plan.argv.data());
  child_fail(plan.report, Step::kExec);
}

// Closes the pipe ends it holds unless released (the error paths of the constructor).
struct Pipe {
  int read = -1, write = -1;
  void open(const std::string& program) {
    int fds[2];
    if (::pipe2(fds, O_CLOEXEC) != 0) throw std::system_error(errno, std::generic_category(), "pipe for " + program);
    read = fds[0];
    write = fds[1];
  }
  ~Pipe() {
    close_fd(read);
    close_fd(write);
  }
};

}  // namespace

std::string find_program(const std::string& name) {
  if (name.find('/') != std::string::npos) return name;
  const char* env = std::getenv("PATH");
  const std::string path = env != nullptr && *env != '\0' ? env : "/usr/local/bin:/usr/bin:/bin";
  size_t begin = 0;
  while (begin <= path.size()) {
    size_t end = path.find(':', begin);
    if (end == std::string::npos) end = path.size();
    const std::string dir = end > begin ? path.substr(begin, end - begin) : ".";
    const std::string candidate = dir + "/" + name;
    struct stat st {};
    if (::stat(candidate.c_str(), &st) == 0 && S_ISREG(st.st_mode) && ::access(candidate.c_str(), X_OK) == 0) {
      return candidate;
    }
    begin = end + 1;
  }
  return "";
}

Subprocess::Subprocess(Options options) {
  if (options.argv.empty()) throw std::invalid_argument("Subprocess: empty argv");
  program_ = options.argv[0];
  ChildPlan plan;
  plan.path = options.find_on_path ? find_program(program_) : program_;
  if (plan.path.empty()) throw std::system_error(ENOENT, std::generic_category(), "cannot start " + program_ + ": not found on PATH");
  for (auto& arg : options.argv) plan.argv.push_back(arg.data());
  plan.argv.push_back(nullptr);
  CPU_ZERO(&plan.cpus);
  for (int c : options.cpus) {
    if (c >= 0 && c < CPU_SETSIZE) CPU_SET(c, &plan.cpus);
  }
  plan.pin = CPU_COUNT(&plan.cpus) > 0;
  if (!options.log_path.empty()) plan.log = options.log_path.c_str();
  plan.keep_fds = &options.keep_fds;
  plan.parent = ::getpid();
  Pipe in, out, report;
  if (options.pipe_stdin) in.open(program_);
  if (options.pipe_stdout) out.open(program_);
  report.open(program_);
  plan.stdin_read = in.read;
  plan.stdout_write = out.write;
  plan.report = report.write;

  const pid_t pid = ::fork();
  if (pid < 0) throw std::system_error(errno, std::generic_category(), "fork for " + program_);
  if (pid == 0) run_child(plan);
  ::setpgid(pid, pid);  // also here, so the group exists whichever process runs first
  close_fd(report.write);
  close_fd(in.read);
  close_fd(out.write);
  ChildFailure failure{};
  ssize_t got;
  while ((got = ::read(report.read, &failure, sizeof failure)) < 0 && errno == EINTR) {
  }
  if (got == sizeof failure) {  // the child could not exec and has exited
    int status = 0;
    while (::waitpid(pid, &status, 0) < 0 && errno == EINTR) {
    }
    throw std::system_error(failure.error, std::generic_category(),
                            "cannot start " + program_ + ": " + step_text(failure.step) +
                                (failure.step == Step::kLog ? " " + options.log_path : std::string()));
  }
  pid_ = pid;
  stdin_ = std::exchange(in.write, -1);
  stdout_ = std::exchange(out.read, -1);
}

Subprocess::~Subprocess() { release(); }

Subprocess::Subprocess(Subprocess&& other) noexcept
    : program_(std::move(other.program_)),
      pid_(std::exchange(other.pid_, -1)),
      reaped_(std::exchange(other.reaped_, false)),
      status_(std::exchange(other.status_, std::nullopt)),
      stdin_(std::exchange(other.stdin_, -1)),
      stdout_(std::exchange(other.stdout_, -1)) {}

Subprocess& Subprocess::operator=(Subprocess&& other) noexcept {
  if (this != &other) {
    release();
    program_ = std::move(other.program_);
    pid_ = std::exchange(other.pid_, -1);
    reaped_ = std::exchange(other.reaped_, false);
    status_ = std::exchange(other.status_, std::nullopt);
    stdin_ = std::exchange(other.stdin_, -1);
    stdout_ = std::exchange(other.stdout_, -1);
  }
  return *this;
}

void Subprocess::release() noexcept {
  close_stdin();
  close_stdout();
  if (running()) stop(kDefaultGrace);
}

bool Subprocess::poll() {
  if (!running()) return true;
  int status = 0;
  const pid_t r = ::waitpid(pid_, &status, WNOHANG);
  if (r == pid_) {
    reaped_ = true;
    status_ = status;
  } else if (r < 0 && errno == ECHILD) {  // someone else reaped it (SIGCHLD ignored?)
    reaped_ = true;
    status_.reset();
  }
  return reaped_;
}

std::optional<int> Subprocess::wait() {
  while (running()) {
    int status = 0;
    const pid_t r = ::waitpid(pid_, &status, 0);
    if (r == pid_) {
      reaped_ = true;
      status_ = status;
    } else if (r < 0 && errno != EINTR) {
      reaped_ = true;
      status_.reset();
    }
  }
  return status_;
}

bool Subprocess::wait_for(std::chrono::milliseconds timeout) {
  const auto deadline = std::chrono::steady_clock::now() + timeout;
  while (!poll()) {
    if (std::chrono::steady_clock::now() >= deadline) return false;
    std::this_thread::sleep_for(std::chrono::milliseconds(2));
  }
  return true;
}

void Subprocess::signal(int sig) const {
  if (running()) ::kill(pid_, sig);
}

void Subprocess::signal_group(int sig) const {
  if (!running()) return;
  if (::kill(-pid_, sig) != 0 && errno == ESRCH) ::kill(pid_, sig);  // no group (yet)
}

void Subprocess::stop(std::chrono::milliseconds grace) {
  if (!running()) return;
  signal_group(SIGTERM);
  if (wait_for(grace)) return;
  signal_group(SIGKILL);
  wait_for(kKillWait);
}

void Subprocess::close_stdin() { close_fd(stdin_); }
void Subprocess::close_stdout() { close_fd(stdout_); }

std::string describe_exit(int status) {
  if (WIFEXITED(status)) return "exit code " + std::to_string(WEXITSTATUS(status));
  if (WIFSIGNALED(status)) return std::string("killed by signal ") + ::strsignal(WTERMSIG(status));
  return "status " + std::to_string(status);
}

}  // namespace polyak
