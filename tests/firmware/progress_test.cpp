// The progress line of long commands: drawn on a terminal, rate-limited, nothing otherwise.
#include "linetrack/firmware/progress.hpp"

#include <gtest/gtest.h>

#include <thread>

namespace linetrack::firmware {
namespace {

TEST(Progress, NothingWhenNotATerminal) {
  Progress p("test", false);
  for (int i = 0; i < 100; ++i) {
    p.update(i, 100, "detail");
  }
  EXPECT_FALSE(p.enabled());
  EXPECT_EQ(p.drawn(), 0);
}

TEST(Progress, OnATerminalAtMostFiveLinesASecond) {
  testing::internal::CaptureStderr();
  int drawn = 0;
  {
    Progress p("test", true);
    for (int i = 0; i < 1000; ++i) {
      p.update(i, 1000);  // a tight loop: all but the first within 200 ms of it
    }
    drawn = p.drawn();
  }
  const std::string err = testing::internal::GetCapturedStderr();
  EXPECT_GE(drawn, 1);
  // However slow the machine: 1000 updates never take 200 s.
  EXPECT_LT(drawn, 1000);
  EXPECT_NE(err.find("test:"), std::string::npos);
  EXPECT_NE(err.find("\r\033[K"), std::string::npos);  // redrawn in place, cleared at the end
}

}  // namespace
}  // namespace linetrack::firmware
