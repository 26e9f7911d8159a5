#include "common/csv.h"

#include <algorithm>
#include <cerrno>
#include <charconv>
#include <cmath>
#include <cstring>
#include <fstream>
#include <sstream>
#include <stdexcept>

namespace polyak {

CsvWriter::CsvWriter(const std::string& path, std::initializer_list<const char*> columns, bool append)
    : CsvWriter(path, std::vector<std::string>(columns.begin(), columns.end()), append) {}

CsvWriter::CsvWriter(const std::string& path, const std::vector<std::string>& columns, bool append)
    : file_(std::fopen(path.c_str(), append ? "a" : "w")), columns_(columns.size()), path_(path) {
  if (!file_) throw std::runtime_error("cannot create " + path + ": " + std::strerror(errno));
  if (append && std::ftell(file_) > 0) return;  // the header is there already
  const char* sep = "";
  for (const std::string& c : columns) {
    std::fprintf(file_, "%s%s", sep, c.c_str());
    sep = ",";
  }
  std::fputc('\n', file_);
  flush();
}

CsvWriter::~CsvWriter() { std::fclose(file_); }

void CsvWriter::row(std::initializer_list<double> values) { row(std::span<const double>(values.begin(), values.size())); }

void CsvWriter::row(std::span<const double> values) {
  if (values.size() != columns_) throw std::logic_error("csv row has the wrong number of values");
  const char* sep = "";
  for (double v : values) {
    // Integers print exactly, everything else with enough digits to round-trip a float.
    if (std::floor(v) == v && std::fabs(v) < 1e15) {
      std::fprintf(file_, "%s%.0f", sep, v);
    } else {
      std::fprintf(file_, "%s%.9g", sep, v);
    }
    sep = ",";
  }
  std::fputc('\n', file_);
  flush();
}

void CsvWriter::flush() {
  // A full disk must not lose rows silently: stdio reports the failed write here.
  if (std::fflush(file_) != 0 || std::ferror(file_)) {
    const int err = errno;
    std::clearerr(file_);
    throw std::runtime_error("writing " + path_ + ": " + std::strerror(err));
  }
}

std::vector<std::string> split_csv_line(const std::string& line) {
  std::vector<std::string> cells;
  std::stringstream ss(line);
  for (std::string cell; std::getline(ss, cell, ',');) cells.push_back(cell);
  if (!line.empty() && line.back() == ',') cells.emplace_back();
  return cells;
}

std::string_view trim_csv_cell(std::string_view s) {
  const auto is_space = [](char c) { return c == ' ' || c == '\t' || c == '\r'; };
  while (!s.empty() && is_space(s.front())) s.remove_prefix(1);
  while (!s.empty() && is_space(s.back())) s.remove_suffix(1);
  return s;
}

namespace {

template <typename T>
std::optional<T> parse_finite(std::string_view text) {
  if (text.size() > 1 && text[0] == '+' && text[1] != '-') text.remove_prefix(1);
  if (text.empty()) return std::nullopt;
  const char* end = text.data() + text.size();
  T value;
  const auto [ptr, ec] = std::from_chars(text.data(), end, value);
  if (ec != std::errc() || ptr != end || !std::isfinite(value)) return std::nullopt;
  return value;
}

}  // namespace

size_t count_csv_cells(std::string_view line) {
  if (trim_csv_cell(line).empty()) return 0;
  return size_t(std::count(line.begin(), line.end(), ',')) + 1;
}

std::string_view next_csv_cell(std::string_view& rest) {
  const size_t comma = rest.find(',');
  const std::string_view cell = rest.substr(0, comma);
  rest = comma == std::string_view::npos ? std::string_view() : rest.substr(comma + 1);
  return trim_csv_cell(cell);
}

std::optional<double> parse_finite_double(std::string_view text) { return parse_finite<double>(text); }
std::optional<float> parse_finite_float(std::string_view text) { return parse_finite<float>(text); }

CsvReader::CsvReader(std::istream& in, std::string source) : in_(in), source_(std::move(source)) {}

bool CsvReader::next_row(std::vector<std::string_view>& cells) {
  cells.clear();
  while (std::getline(in_, line_)) {
    ++line_number_;
    if (!line_.empty() && line_.back() == '\r') line_.pop_back();
    const size_t n = count_csv_cells(line_);
    if (n == 0) continue;
    std::string_view rest = line_;
    for (size_t i = 0; i < n; ++i) cells.push_back(next_csv_cell(rest));
    return true;
  }
  if (in_.bad()) throw std::runtime_error(source_ + ": read error after line " + std::to_string(line_number_));
  return false;
}

CsvTable CsvTable::read(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw std::runtime_error("cannot open " + path + ": " + std::strerror(errno));
  return parse(in, path);
}

CsvTable CsvTable::parse(std::istream& in, const std::string& source) {
  CsvReader reader(in, source);
  CsvTable table;
  table.source_ = source;
  std::vector<std::string_view> cells;
  if (!reader.next_row(cells)) throw std::runtime_error(source + " is empty: no header");
  table.header_line_ = reader.line_number();
  table.header_.assign(cells.begin(), cells.end());
  while (reader.next_row(cells)) {
    if (cells.size() != table.header_.size()) {
      throw std::runtime_error(source + ":" + std::to_string(reader.line_number()) + ": " + std::to_string(cells.size()) +
                               " cells, the header has " + std::to_string(table.header_.size()));
    }
    table.rows_.emplace_back(cells.begin(), cells.end());
    table.line_numbers_.push_back(reader.line_number());
  }
  return table;
}

std::optional<size_t> CsvTable::find_column(std::string_view name) const {
  const auto it = std::find(header_.begin(), header_.end(), name);
  if (it == header_.end()) return std::nullopt;
  return size_t(it - header_.begin());
}

size_t CsvTable::column(std::string_view name) const {
  if (const auto c = find_column(name)) return *c;
  throw std::runtime_error(source_ + ":" + std::to_string(header_line_) + ": no column " + std::string(name) +
                           " in the header");
}

double CsvTable::number(size_t r, size_t column) const {
  const std::string& text = cell(r, column);
  if (const auto v = parse_finite_double(text)) return *v;
  throw std::runtime_error(source_ + ":" + std::to_string(line_number(r)) + ":" + std::to_string(column + 1) + ": " +
                           header_.at(column) + " '" + text + "' is not a number");
}

}  // namespace polyak
