// Learning curves: eval.csv is read by column name and refused line by line when malformed;
// across runs the curves are compared where all of them were evaluated, interpolated at
// every x at which any of them was.
#include "deploy/plot.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <fstream>

#include "tests/support/fake_run.h"

namespace polyak::deploy {
namespace {
namespace fs = std::filesystem;
using ::testing::HasSubstr;

LearningCurve curve(std::vector<std::pair<double, double>> steps_and_returns) {
  LearningCurve c;
  for (auto [x, y] : steps_and_returns) c.points.push_back({x, x / 100, y, 1});
  return c;
}

TEST(AcrossRunsTest, ComparesRunsOnlyWhereAllOfThemWereEvaluated) {
  const auto a = curve({{0, 0}, {10, 10}, {20, 20}});
  const auto b = curve({{5, 100}, {15, 100}, {25, 100}});
  const auto r = across_runs({a, b}, XAxis::kEnvSteps);
  // Common range [5, 20]: a's 10 and 20, b's 5 and 15.
  EXPECT_EQ(r.x, (std::vector<double>{5, 10, 15, 20}));
  // a interpolated: 5, 10, 15, 20; b: 100 everywhere (its 20 lies between 15 and 25).
  EXPECT_EQ(r.mean, (std::vector<double>{52.5, 55, 57.5, 60}));
  EXPECT_EQ(r.min, (std::vector<double>{5, 10, 15, 20}));
  EXPECT_EQ(r.max, (std::vector<double>{100, 100, 100, 100}));
}

TEST(AcrossRunsTest, UsesTheChosenAxisAndNeedsTwoOverlappingRuns) {
  const auto a = curve({{0, 0}, {100, 10}});  // wall_s 0, 1
  const auto b = curve({{0, 2}, {200, 4}});   // wall_s 0, 2
  EXPECT_EQ(across_runs({a, b}, XAxis::kWallSeconds).x, (std::vector<double>{0, 1}));
  EXPECT_EQ(across_runs({a, b}, XAxis::kWallSeconds).mean, (std::vector<double>{1, 6.5}));  // b at 1 s: 3
  EXPECT_TRUE(across_runs({a}, XAxis::kEnvSteps).x.empty());
  EXPECT_TRUE(across_runs({curve({{0, 0}, {1, 1}}), curve({{5, 0}, {6, 1}})}, XAxis::kEnvSteps).x.empty());
}

class ReadCurveTest : public ::testing::Test {
 protected:
  ReadCurveTest() : scratch_("read-curve") { fs::create_directories(run()); }
  fs::path run() const { return scratch_.path() / "my_run"; }
  void write_eval(const std::string& text) const { std::ofstream(run() / "eval.csv") << text; }
  test::ScratchDir scratch_;
};

TEST_F(ReadCurveTest, ReadsColumnsByNameAndNamesTheCurveAfterTheRun) {
  write_eval("env_steps,updates,wall_s,policy_version,return_mean,return_std,episodes\n"
             "2000,1000,3.5,100,-1200.5,80.25,10\n"
             "4000,3000,7,300,-900,60,10\n");
  const auto c = read_learning_curve(run().string() + "/");
  EXPECT_EQ(c.name, "my_run");
  ASSERT_EQ(c.points.size(), 2u);
  EXPECT_EQ(c.points[0].env_steps, 2000);
  EXPECT_EQ(c.points[0].wall_s, 3.5);
  EXPECT_EQ(c.points[0].return_mean, -1200.5);
  EXPECT_EQ(c.points[0].return_std, 80.25);
  EXPECT_EQ(c.points[1].return_mean, -900);
}

TEST_F(ReadCurveTest, AMalformedRowIsNamedByFileAndLine) {
  write_eval("env_steps,updates,wall_s,policy_version,return_mean,return_std,episodes\n"
             "2000,1000,3.5,100,-1200.5,80.25,10\n"
             "4000,3000,7,300,oops,60,10\n");
  try {
    read_learning_curve(run().string());
    FAIL() << "read a malformed eval.csv";
  } catch (const std::runtime_error& e) {
    EXPECT_THAT(e.what(), HasSubstr((run() / "eval.csv").string() + ":3"));
    EXPECT_THAT(e.what(), HasSubstr("return_mean 'oops'"));
  }
  write_eval("env_steps,updates,wall_s,policy_version,return_mean,return_std,episodes\n4000,3000\n");
  EXPECT_THROW(read_learning_curve(run().string()), std::runtime_error);
  write_eval("env_steps,updates,wall_s\n4000,3000,2\n");  // no return_mean column
  EXPECT_THROW(read_learning_curve(run().string()), std::runtime_error);
}

TEST_F(ReadCurveTest, AMissingOrEmptyEvalCsvIsAUsageError) {
  EXPECT_THROW(read_learning_curve(run().string()), std::invalid_argument);
  write_eval("env_steps,updates,wall_s,policy_version,return_mean,return_std,episodes\n");
  EXPECT_THROW(read_learning_curve(run().string()), std::invalid_argument);
  EXPECT_THROW(read_learning_curve((scratch_.path() / "nowhere").string()), std::invalid_argument);
}

}  // namespace
}  // namespace polyak::deploy
