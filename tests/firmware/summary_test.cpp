// A figure that was not measured is never printed as a number: where the camera is not the
// simulated cell's, the true errors are unknown (null in JSON, "not measured" in text).
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <nlohmann/json.hpp>
#include <sstream>

#include "linetrack/firmware/sim_job.hpp"

namespace linetrack::firmware {
namespace {

using ::testing::HasSubstr;
using ::testing::Not;

TEST(RunSummaryOutput, UnmeasuredErrorsAreNullAndSaySo) {
  RunSummary s;
  s.cycles = 10;
  s.path_error_measured = false;
  s.pixel_error_measured = false;
  std::ostringstream json;
  print_summary_json(json, s);
  const nlohmann::json j = nlohmann::json::parse(json.str());
  EXPECT_TRUE(j["mean_path_error_mm"].is_null());
  EXPECT_TRUE(j["max_path_error_mm"].is_null());
  EXPECT_TRUE(j["mean_pixel_error_px"].is_null());
  EXPECT_TRUE(j["max_pixel_error_px"].is_null());
  std::ostringstream text;
  print_summary_text(text, s);
  EXPECT_THAT(text.str(), HasSubstr("path error        not measured"));
  EXPECT_THAT(text.str(), HasSubstr("pixel error       not measured"));
  EXPECT_TRUE(j["traverse_s"].is_null());
  EXPECT_THAT(text.str(), HasSubstr("traverse          not measured"));
}

TEST(RunSummaryOutput, MeasuredErrorsAreNumbers) {
  RunSummary s;
  s.path_error_measured = true;
  s.pixel_error_measured = true;
  s.mean_path_error_mm = 0.25;
  s.mean_pixel_error_px = 0.5;
  s.traverse_measured = true;
  s.traverse_s = 2.5;
  std::ostringstream json;
  print_summary_json(json, s);
  const nlohmann::json j = nlohmann::json::parse(json.str());
  EXPECT_DOUBLE_EQ(j["mean_path_error_mm"].get<double>(), 0.25);
  EXPECT_DOUBLE_EQ(j["mean_pixel_error_px"].get<double>(), 0.5);
  EXPECT_DOUBLE_EQ(j["traverse_s"].get<double>(), 2.5);
  std::ostringstream text;
  print_summary_text(text, s);
  EXPECT_THAT(text.str(), Not(HasSubstr("not measured")));
}

}  // namespace
}  // namespace linetrack::firmware
