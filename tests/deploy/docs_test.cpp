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
#include "learner/metrics_log.h"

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
  const auto tags = learner::logged_tags();  // learner/metrics_log.cpp's table
  EXPECT_GE(tags.size(), 17u);
  for (const auto& t : tags) EXPECT_NE(page.find("`" + t + "`"), std::string::npos) << t << " is not in metrics.md";
}

TEST(DocsTest, TheMetricReferenceListsTheCsvColumnsAsWritten) {
  const std::string page = slurp(kSource + "/deploy/docs/metrics.md");
  auto joined = [](const std::vector<std::string>& columns) {
    std::string text;
    for (const auto& c : columns) text += (text.empty() ? "" : ", ") + c;
    return text;
  };
  for (const auto& [file, columns] : {std::pair{"eval.csv", learner::evaluation_columns()},
                                      std::pair{"metrics.csv", learner::training_columns()},
                                      std::pair{"episodes.csv", learner::episode_columns()}}) {
    EXPECT_NE(page.find("| `" + std::string(file) + "` | `" + joined(columns) + "`"), std::string::npos)
        << file << ": " << joined(columns);
  }
}

}  // namespace
}  // namespace polyak
