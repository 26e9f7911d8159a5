#include "common/csv.h"

#include <cmath>
#include <sstream>
#include <stdexcept>

namespace polyak {

CsvWriter::CsvWriter(const std::string& path, std::initializer_list<const char*> columns, bool append)
    : CsvWriter(path, std::vector<std::string>(columns.begin(), columns.end()), append) {}

CsvWriter::CsvWriter(const std::string& path, const std::vector<std::string>& columns, bool append)
    : file_(std::fopen(path.c_str(), append ? "a" : "w")), columns_(columns.size()) {
  if (!file_) throw std::runtime_error("cannot create " + path);
  if (append && std::ftell(file_) > 0) return;  // the header is there already
  const char* sep = "";
  for (const std::string& c : columns) {
    std::fprintf(file_, "%s%s", sep, c.c_str());
    sep = ",";
  }
  std::fputc('\n', file_);
  std::fflush(file_);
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
  std::fflush(file_);
}

std::vector<std::string> split_csv_line(const std::string& line) {
  std::vector<std::string> cells;
  std::stringstream ss(line);
  for (std::string cell; std::getline(ss, cell, ',');) cells.push_back(cell);
  if (!line.empty() && line.back() == ',') cells.emplace_back();
  return cells;
}

}  // namespace polyak
