// Reading CSV: cells split and trimmed, blank lines and \r skipped, numbers parsed whole and
// finite, a table's columns found by name, and every refusal naming the file, the line,
// the column and the bad text.
#include "common/csv.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <fstream>
#include <limits>
#include <sstream>
#include <string>
#include <vector>

#include "tests/support/files.h"

namespace polyak {
namespace {

using ::testing::ElementsAre;
using ::testing::HasSubstr;
using ::testing::StrEq;
using ::testing::ThrowsMessage;

CsvTable table_of(const std::string& text) {
  std::istringstream in(text);
  return CsvTable::parse(in, "t.csv");
}

TEST(CsvCellsTest, SplitsOnCommasTrimmingSpacesTabsAndCarriageReturns) {
  std::string_view rest = " a ,\tb,,c\r";
  EXPECT_EQ(count_csv_cells(rest), 4u);
  EXPECT_EQ(next_csv_cell(rest), "a");
  EXPECT_EQ(next_csv_cell(rest), "b");
  EXPECT_EQ(next_csv_cell(rest), "");  // an empty cell between two commas
  EXPECT_EQ(next_csv_cell(rest), "c");
  EXPECT_EQ(rest, "");
  EXPECT_EQ(count_csv_cells("1,"), 2u);  // a trailing comma ends with an empty cell
  EXPECT_EQ(count_csv_cells(" \r"), 0u);  // a blank line has none
}

TEST(CsvNumberTest, ParsesOnlyAWholeFiniteDecimalNumber) {
  EXPECT_EQ(parse_finite_double("-1200.5"), -1200.5);
  EXPECT_EQ(parse_finite_double("+3e2"), 300.0);
  EXPECT_EQ(parse_finite_float("0.72940742969512939"), 0.72940742969512939f);  // the nearest float
  EXPECT_EQ(parse_finite_double(""), std::nullopt);
  EXPECT_EQ(parse_finite_double("1.5x"), std::nullopt);   // trailing garbage
  EXPECT_EQ(parse_finite_double(" 1"), std::nullopt);     // not trimmed here: the reader trims
  EXPECT_EQ(parse_finite_double("+-1"), std::nullopt);
  EXPECT_EQ(parse_finite_double("nan"), std::nullopt);
  EXPECT_EQ(parse_finite_double("inf"), std::nullopt);
  EXPECT_EQ(parse_finite_float("1e39"), std::nullopt);    // out of float's range
}

TEST(CsvReaderTest, ReadsRowsSkippingBlankLinesAndCountingEveryLine) {
  std::istringstream in("x,y\r\n\n1, 2\n  \n3,4,\n");
  CsvReader reader(in, "r.csv");
  std::vector<std::string_view> cells;
  ASSERT_TRUE(reader.next_row(cells));
  EXPECT_THAT(cells, ElementsAre("x", "y"));
  EXPECT_EQ(reader.line_number(), 1u);
  ASSERT_TRUE(reader.next_row(cells));
  EXPECT_THAT(cells, ElementsAre("1", "2"));
  EXPECT_EQ(reader.line_number(), 3u);  // line 2 was blank
  ASSERT_TRUE(reader.next_row(cells));
  EXPECT_THAT(cells, ElementsAre("3", "4", ""));
  EXPECT_EQ(reader.line_number(), 5u);
  EXPECT_EQ(reader.line(), "3,4,");
  EXPECT_FALSE(reader.next_row(cells));
  EXPECT_TRUE(cells.empty());
}

TEST(CsvTableTest, GivesColumnsByNameAndNumbersFromCells) {
  const CsvTable t = table_of("env_steps,wall_s,return_mean\n2000,3.5,-1200.5\n\n4000,7,-900\n");
  EXPECT_THAT(t.header(), ElementsAre("env_steps", "wall_s", "return_mean"));
  ASSERT_EQ(t.rows(), 2u);
  EXPECT_EQ(t.column("return_mean"), 2u);
  EXPECT_EQ(t.find_column("episodes"), std::nullopt);
  EXPECT_EQ(t.cell(1, "env_steps"), "4000");
  EXPECT_EQ(t.number(0, "return_mean"), -1200.5);
  EXPECT_EQ(t.number(1, 1), 7.0);
  EXPECT_EQ(t.line_number(1), 4u);
}

TEST(CsvTableTest, ABadNumberIsNamedByFileLineColumnAndText) {
  const CsvTable t = table_of("env_steps,return_mean\n2000,-1\n4000,oops\n");
  EXPECT_THAT([&] { t.number(1, "return_mean"); },
              ThrowsMessage<std::runtime_error>(StrEq("t.csv:3:2: return_mean 'oops' is not a number")));
  EXPECT_EQ(t.number(0, "return_mean"), -1.0);
}

TEST(CsvTableTest, ARowOfTheWrongWidthIsNamedByFileAndLine) {
  EXPECT_THAT([] { table_of("a,b,c\n1,2,3\n4,5\n"); },
              ThrowsMessage<std::runtime_error>(StrEq("t.csv:3: 2 cells, the header has 3")));
}

TEST(CsvTableTest, AMissingColumnOrHeaderIsNamed) {
  const CsvTable t = table_of("\na,b\n1,2\n");
  EXPECT_THAT([&] { t.column("c"); }, ThrowsMessage<std::runtime_error>(StrEq("t.csv:2: no column c in the header")));
  EXPECT_THAT([] { table_of("\n\n"); }, ThrowsMessage<std::runtime_error>(StrEq("t.csv is empty: no header")));
}

TEST(CsvTableTest, ReadsAFileAndNamesOneItCannotOpen) {
  TempDir dir;
  const std::string path = (dir.path() / "eval.csv").string();
  std::ofstream(path) << "a,b\n1,2\n";
  EXPECT_EQ(CsvTable::read(path).number(0, "b"), 2.0);
  EXPECT_THAT([&] { CsvTable::read(path + ".missing"); },
              ThrowsMessage<std::runtime_error>(HasSubstr("cannot open " + path + ".missing: No such file")));
}

TEST(CsvTableTest, ReadsWhatCsvWriterWrites) {
  TempDir dir;
  const std::string path = (dir.path() / "metrics.csv").string();
  {
    CsvWriter writer(path, {"step", "loss"});
    writer.row({1, 0.25});
    writer.row({2, 1.0 / 3.0});
  }
  const CsvTable t = CsvTable::read(path);
  ASSERT_EQ(t.rows(), 2u);
  EXPECT_EQ(t.number(1, "step"), 2.0);
  EXPECT_EQ(float(t.number(1, "loss")), float(1.0 / 3.0));  // nine digits: a float round-trips
}

}  // namespace
}  // namespace polyak
