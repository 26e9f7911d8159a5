// CSV files: append-only writing of run metrics (eval.csv, metrics.csv, episodes.csv), and
// reading them back, or any small CSV with a header (tests/data, actions files).
//
// The dialect is Polyak's own, not RFC 4180: cells are separated by commas with no quoting
// (our files hold numbers and names), lines end in \n or \r\n, a trailing comma ends with
// an empty cell. Readers trim spaces and tabs around every cell and skip blank lines.
#pragma once

#include <cstdio>
#include <initializer_list>
#include <istream>
#include <optional>
#include <string>
#include <span>
#include <string_view>
#include <vector>

namespace polyak {

// Each row is flushed when written, so a crash loses at most the row being written.
class CsvWriter {
 public:
  // Creates or truncates `path` and writes the header; with `append`, adds to an existing
  // file instead (the header only if it is empty). Throws std::runtime_error.
  CsvWriter(const std::string& path, std::initializer_list<const char*> columns, bool append = false);
  CsvWriter(const std::string& path, const std::vector<std::string>& columns, bool append = false);
  ~CsvWriter();
  CsvWriter(const CsvWriter&) = delete;
  CsvWriter& operator=(const CsvWriter&) = delete;

  // Writes one row; `values` must match the header's column count. Throws
  // std::runtime_error naming the file and errno's text when it cannot be written.
  void row(std::initializer_list<double> values);
  void row(std::span<const double> values);

 private:
  void flush();

  std::FILE* file_;
  size_t columns_;
  std::string path_;
};

// The cells of one line of such a file, untrimmed; a trailing comma ends with an empty
// cell.
std::vector<std::string> split_csv_line(const std::string& line);

// `text` without the spaces, tabs and \r around it.
std::string_view trim_csv_cell(std::string_view text);
// The number of cells of `line`: its commas plus one, none for a blank line.
size_t count_csv_cells(std::string_view line);
// Splits the next cell off the front of `rest` (up to the next comma, or all of it) and
// returns it trimmed; allocates nothing.
std::string_view next_csv_cell(std::string_view& rest);

// A finite number in decimal making up the whole of `text` (a leading '+' allowed; no
// spaces, hex, inf or nan), or nothing. Exact: what std::from_chars reads.
std::optional<double> parse_finite_double(std::string_view text);
std::optional<float> parse_finite_float(std::string_view text);

// Reads a CSV stream one row at a time, counting lines for error messages. Blocks only on
// the stream; throws std::runtime_error naming `source` if the stream fails while reading
// (not at its end). Does not check that rows are as wide as anything: CsvTable does.
class CsvReader {
 public:
  // `source` (a path, or a name for a stream) names the stream in errors.
  CsvReader(std::istream& in, std::string source);

  // The next non-blank line's cells, trimmed, into `cells` (views into the reader's line,
  // valid until the next call); false at the end of the stream. Allocates nothing once the
  // line buffer and `cells` have grown to the longest row.
  bool next_row(std::vector<std::string_view>& cells);
  // The line number (from 1) and the text (without its \r) of the row last read.
  size_t line_number() const { return line_number_; }
  const std::string& line() const { return line_; }
  const std::string& source() const { return source_; }

 private:
  std::istream& in_;
  std::string source_;
  std::string line_;
  size_t line_number_ = 0;
};

// A whole CSV file with a header: columns by name, numbers checked. A value; rows are
// numbered from 0 after the header, and every error names the source and the line in it:
//   "runs/a/eval.csv:3: 2 cells, the header has 7"
//   "runs/a/eval.csv:3:5: return_mean 'oops' is not a number"   (line 3, column 5)
class CsvTable {
 public:
  // Reads the file at `path`; throws std::runtime_error "cannot open PATH: <errno text>".
  static CsvTable read(const std::string& path);
  // Reads `in` to its end. Throws std::runtime_error naming `source` for a stream without a
  // header (no non-blank line) or a row whose cell count is not the header's.
  static CsvTable parse(std::istream& in, const std::string& source);

  const std::string& source() const { return source_; }
  const std::vector<std::string>& header() const { return header_; }
  size_t rows() const { return rows_.size(); }
  const std::vector<std::string>& row(size_t r) const { return rows_.at(r); }
  // The line of the file that row `r` is (the header is line 1 unless blank lines precede it).
  size_t line_number(size_t r) const { return line_numbers_.at(r); }

  // The index of the column called `name`; std::runtime_error "SOURCE:LINE: no column NAME
  // in the header" if there is none.
  size_t column(std::string_view name) const;
  std::optional<size_t> find_column(std::string_view name) const;
  const std::string& cell(size_t r, size_t column) const { return rows_.at(r).at(column); }
  const std::string& cell(size_t r, std::string_view name) const { return cell(r, column(name)); }
  // The cell as a finite number (parse_finite_double); std::runtime_error naming the
  // source, line, column and the text otherwise.
  double number(size_t r, size_t column) const;
  double number(size_t r, std::string_view name) const { return number(r, column(name)); }

 private:
  std::string source_;
  size_t header_line_ = 0;
  std::vector<std::string> header_;
  std::vector<std::vector<std::string>> rows_;
  std::vector<size_t> line_numbers_;
};

}  // namespace polyak
