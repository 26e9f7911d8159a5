// Test helpers for the files a run writes: whole text files and CSV tables.
#pragma once

#include <stdlib.h>

#include <cstdio>
#include <cstdlib>

#include <filesystem>
#include <fstream>
#include <stdexcept>
#include <sstream>
#include <string>
#include <vector>

#include "common/csv.h"

namespace polyak {

// A fresh private directory (mkdtemp under the system's temporary directory), removed with
// everything in it when the object goes, unless POLYAK_KEEP_TEST_DIRS is set (to read a
// failed run's logs afterwards).
class TempDir {
 public:
  TempDir() {
    std::string pattern = (std::filesystem::temp_directory_path() / "polyak-test-XXXXXX").string();
    if (::mkdtemp(pattern.data()) == nullptr) throw std::runtime_error("mkdtemp failed for " + pattern);
    path_ = pattern;
  }
  ~TempDir() {
    if (std::getenv("POLYAK_KEEP_TEST_DIRS") != nullptr) {
      std::fprintf(stderr, "kept %s (POLYAK_KEEP_TEST_DIRS)\n", path_.c_str());
      return;
    }
    std::error_code ignored;
    std::filesystem::remove_all(path_, ignored);
  }
  TempDir(const TempDir&) = delete;
  TempDir& operator=(const TempDir&) = delete;
  const std::filesystem::path& path() const { return path_; }

 private:
  std::filesystem::path path_;
};

}  // namespace polyak

namespace polyak::test {

// The whole file ("" if it cannot be read).
inline std::string slurp(const std::filesystem::path& path) {
  std::ifstream in(path);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

// Rows of comma-separated cells, the header included; blank lines skipped (common/csv.h's
// CsvReader; no width check, see CsvTable for one).
inline std::vector<std::vector<std::string>> read_csv(const std::filesystem::path& path) {
  std::vector<std::vector<std::string>> rows;
  std::ifstream in(path);
  CsvReader reader(in, path.string());
  for (std::vector<std::string_view> cells; reader.next_row(cells);) rows.emplace_back(cells.begin(), cells.end());
  return rows;
}

}  // namespace polyak::test
