// Test helper: reads the small CSV files of tests/data (Gymnasium reference trajectories)
// and the CSV written by run_rollout, by column name.
#pragma once

#include <cstdlib>
#include <fstream>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>

namespace polyak::testing {

class Csv {
 public:
  static Csv parse(std::istream& in) {
    Csv csv;
    std::string line;
    if (std::getline(in, line)) csv.header_ = split(line);
    while (std::getline(in, line)) {
      if (!line.empty() && line != "\r") csv.rows_.push_back(split(line));
    }
    return csv;
  }
  static Csv read(const std::string& path) {
    std::ifstream in(path);
    if (!in) throw std::runtime_error("cannot open " + path);
    return parse(in);
  }
  static Csv from_string(const std::string& text) {
    std::istringstream in(text);
    return parse(in);
  }
  // A file of tests/data.
  static Csv data(const std::string& name) { return read(std::string(POLYAK_TEST_DATA_DIR) + "/" + name); }

  const std::vector<std::string>& header() const { return header_; }
  std::size_t rows() const { return rows_.size(); }
  const std::vector<std::string>& row(std::size_t r) const { return rows_.at(r); }

  std::size_t column(const std::string& name) const {
    for (std::size_t c = 0; c < header_.size(); ++c) {
      if (header_[c] == name) return c;
    }
    throw std::out_of_range("no column " + name);
  }
  const std::string& cell(std::size_t r, const std::string& name) const {
    return rows_.at(r).at(column(name));
  }
  double number(std::size_t r, const std::string& name) const {
    const std::string& text = cell(r, name);
    if (text.empty()) throw std::runtime_error("empty cell " + name);
    return std::strtod(text.c_str(), nullptr);
  }
  int flag(std::size_t r, const std::string& name) const { return std::stoi(cell(r, name)); }

 private:
  static std::vector<std::string> split(std::string line) {
    if (!line.empty() && line.back() == '\r') line.pop_back();  // the seed files end lines with CRLF
    std::vector<std::string> fields;
    std::string field;
    std::istringstream in(line);
    while (std::getline(in, field, ',')) fields.push_back(field);
    if (!line.empty() && line.back() == ',') fields.emplace_back();  // trailing empty cell
    return fields;
  }

  std::vector<std::string> header_;
  std::vector<std::vector<std::string>> rows_;
};

}  // namespace polyak::testing
