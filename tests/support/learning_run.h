// A Pendulum-v1 TD3 run that learns in few env steps, for the tests that must show a run
// not only finishing but learning through a fault (tests/fault): 64-64 networks, batch
// 100, one update per env step, prioritized replay with 3-step returns, as
// deploy/configs/pendulum-td3-fast.toml was before it took four updates per env step (first
// evaluation >= -200 after 3000-6000 steps; one update per step keeps the tests quick).
// Seed 16: undisturbed, 8000 steps end at about -150 over 10 evaluation episodes (other
// seeds' evaluation starts can be harder: seeds 12 and 13 end near -200 however well
// trained).
//
// A test changes or adds any key before writing the file:
//   auto run = test::learning_pendulum("flood", dir / "runs");
//   run["topology"]["shards"] = "1";
//   run["replay"]["durability"] = "\"fsync\"";
//   run.write(dir / "flood.toml");
#pragma once

#include <filesystem>
#include <fstream>
#include <map>
#include <regex>
#include <string>

namespace polyak::test {

// A run's TOML as tables of key -> value, values in TOML syntax (strings quoted).
struct RunToml {
  std::map<std::string, std::map<std::string, std::string>> tables;

  std::map<std::string, std::string>& operator[](const std::string& table) { return tables[table]; }
  std::string text() const {
    std::string out;
    for (const auto& [table, keys] : tables) {
      out += "[" + table + "]\n";
      for (const auto& [key, value] : keys) out += key + " = " + value + "\n";
    }
    return out;
  }
  void write(const std::filesystem::path& path) const { std::ofstream(path) << text(); }
};

inline RunToml learning_pendulum(const std::string& name, const std::filesystem::path& runs_dir,
                                 long total_env_steps = 8000) {
  RunToml t;
  t["run"] = {{"name", "\"" + name + "\""}, {"env", "\"Pendulum-v1\""}, {"algo", "\"td3\""}, {"seed", "16"},
              {"total_env_steps", std::to_string(total_env_steps)}, {"runs_dir", "\"" + runs_dir.string() + "\""}};
  t["topology"] = {{"actors", "2"}, {"shards", "2"}};
  t["actor"] = {{"random_steps", "1000"}};
  t["replay"] = {{"capacity", "100000"}, {"min_size", "1000"}, {"samples_per_insert", "100"},
                 {"selector", "\"prioritized\""}, {"n_step", "3"}};
  t["learner"] = {{"hidden", "[64, 64]"}, {"batch_size", "100"}};
  t["eval"] = {{"every_env_steps", "4000"}, {"episodes", "10"}};
  return t;
}

// The final evaluation's mean return from `polyak train`'s last line ("final eval return:
// M ± S (10 episodes) ..."); -1e9 when there is none.
inline double final_eval_return(const std::string& launcher_output) {
  std::smatch m;
  if (!std::regex_search(launcher_output, m, std::regex(R"(final eval return: (-?[0-9.]+) ± [0-9.]+ \(\d+ episodes\))"))) {
    return -1e9;
  }
  return std::stod(m[1]);
}

// The env steps of the launcher's "final eval return: ... after N env steps" line, or -1.
inline long long final_eval_steps(const std::string& launcher_output) {
  std::smatch m;
  if (!std::regex_search(launcher_output, m, std::regex(R"(final eval return: .* after (\d+) env steps)"))) return -1;
  return std::stoll(m[1]);
}

}  // namespace polyak::test
