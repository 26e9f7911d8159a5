// Append-only CSV files for run metrics (eval.csv, metrics.csv, episodes.csv). Each row is
// flushed when written, so a crash loses at most the row being written.
#pragma once

#include <cstdio>
#include <initializer_list>
#include <string>
#include <span>
#include <vector>

namespace polyak {

class CsvWriter {
 public:
  // Creates or truncates `path` and writes the header; with `append`, adds to an existing
  // file instead (the header only if it is empty). Throws std::runtime_error.
  CsvWriter(const std::string& path, std::initializer_list<const char*> columns, bool append = false);
  CsvWriter(const std::string& path, const std::vector<std::string>& columns, bool append = false);
  ~CsvWriter();
  CsvWriter(const CsvWriter&) = delete;
  CsvWriter& operator=(const CsvWriter&) = delete;

  // Writes one row; `values` must match the header's column count.
  void row(std::initializer_list<double> values);
  void row(std::span<const double> values);

 private:
  std::FILE* file_;
  size_t columns_;
};

// The cells of one line of such a file (no quoting: our files hold numbers and names); a
// trailing comma ends with an empty cell.
std::vector<std::string> split_csv_line(const std::string& line);

}  // namespace polyak
