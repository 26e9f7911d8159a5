// The reference pages cannot drift from the code: deploy/docs/config-reference.md holds
// exactly what `polyak config --reference` prints, and deploy/docs/metrics.md documents every
// TensorBoard tag the learner writes and every column of its CSV files.
#include <gtest/gtest.h>

#include <algorithm>
#include <fstream>
#include <iterator>
#include <regex>
#include <set>
#include <string>

#include "common/config.h"

namespace polyak {
namespace {

std::string slurp(const std::string& path) {
  std::ifstream in(path);
  EXPECT_TRUE(in.good()) << path;
  return {std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
}

const std::string kSource = POLYAK_SOURCE_DIR;

TEST(DocsTest, TheConfigReferenceIsTheSchemasOwn) {
  const std::string page = slurp(kSource + "/deploy/docs/config-reference.md");
  const auto table = page.find("### [run]");
  ASSERT_NE(table, std::string::npos);
  EXPECT_EQ(page.substr(table), config_reference())
      << "regenerate the table: build/release/bin/polyak config --reference";
}

TEST(DocsTest, TheMetricReferenceNamesEveryTagTheLearnerWrites) {
  const std::string page = slurp(kSource + "/deploy/docs/metrics.md");
  const std::string learner = slurp(kSource + "/learner/learner_loop.cpp");
  const std::regex tag(R"re(curve\("([a-z_]+/[a-z_]+)")re");
  std::set<std::string> tags;
  for (auto it = std::sregex_iterator(learner.begin(), learner.end(), tag); it != std::sregex_iterator(); ++it) {
    tags.insert((*it)[1]);
  }
  EXPECT_GE(tags.size(), 12u);
  for (const auto& t : tags) EXPECT_NE(page.find("`" + t + "`"), std::string::npos) << t << " is not in metrics.md";
}

TEST(DocsTest, TheMetricReferenceListsTheCsvColumnsAsWritten) {
  const std::string page = slurp(kSource + "/deploy/docs/metrics.md");
  // The learner's CsvWriter headers: CsvWriter name(run_dir + "/eval.csv", {"env_steps", ...}
  const std::string learner = slurp(kSource + "/learner/learner_loop.cpp");
  const std::regex writer(R"re(CsvWriter \w+\(run_dir \+ "/(\w+\.csv)", \{([^}]*)\})re");
  int files = 0;
  for (auto it = std::sregex_iterator(learner.begin(), learner.end(), writer); it != std::sregex_iterator(); ++it) {
    std::string columns = (*it)[2];
    columns.erase(std::remove(columns.begin(), columns.end(), '"'), columns.end());
    EXPECT_NE(page.find("| `" + std::string((*it)[1]) + "` | `" + columns + "`"), std::string::npos)
        << (*it)[1] << ": " << columns;
    ++files;
  }
  EXPECT_EQ(files, 3);
}

}  // namespace
}  // namespace polyak
