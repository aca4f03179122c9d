// The frame's width gate (vision/width_gate.hpp): a run much wider or narrower than the frame's
// median is no line point; where the median cannot be trusted (too few rows, another cable in
// view) the last trusted frame's median judges.
#include "linetrack/vision/width_gate.hpp"

#include <gtest/gtest.h>

#include <array>
#include <span>

namespace linetrack::vision {
namespace {

constexpr RowStatus kOk = RowStatus::kOk;
constexpr RowStatus kSecond = RowStatus::kSecondLine;

TEST(WidthGate, ARunOffTheFramesMedianIsRefusedAndTheMedianReturned) {
  std::array<RowStatus, 5> status{kOk, kOk, kOk, kOk, kOk};
  const std::array<double, 5> width{9.0, 9.2, 8.9, 12.0, 7.0};
  const double median = gate_widths_rt(status, width, 0.15);
  EXPECT_DOUBLE_EQ(median, 9.0);
  EXPECT_EQ(status[3], RowStatus::kBadWidth);
  EXPECT_EQ(status[4], RowStatus::kBadWidth);
  EXPECT_EQ(status[0], kOk);
  // Tolerance 0: no gate, no reference.
  std::array<RowStatus, 5> open{kOk, kOk, kOk, kOk, kOk};
  EXPECT_EQ(gate_widths_rt(open, width, 0.0, 9.0), 0.0);
  EXPECT_EQ(open[3], kOk);
}

// Two rows left in a frame (a crossing cable refused the others), one of them the two cables'
// merged run: without a median of its own the frame is judged by the reference (the merged run
// passed before: its centre 5 px off pulled the path 14 mm off on line D, onto the other cable).
TEST(WidthGate, AFrameWithTooFewRowsIsJudgedByTheReference) {
  std::array<RowStatus, 4> status{kSecond, kSecond, kOk, kOk};
  const std::array<double, 4> width{0.0, 0.0, 18.5, 9.8};
  EXPECT_EQ(gate_widths_rt(status, width, 0.15, 9.5), 0.0);  // no median to pass on
  EXPECT_EQ(status[2], RowStatus::kBadWidth);
  EXPECT_EQ(status[3], kOk);
  // Without a reference (the first frames of a run) nothing is judged.
  std::array<RowStatus, 4> first{kSecond, kSecond, kOk, kOk};
  gate_widths_rt(first, width, 0.15);
  EXPECT_EQ(first[2], kOk);
}

// Another cable in view at a shallow angle: most of the frame's measured rows are the two cables
// merged (11 to 17 px where the cable is 9), the frame's median with them; the reference judges.
TEST(WidthGate, AFrameWithASecondRunInViewIsJudgedByTheReference) {
  std::array<RowStatus, 7> status{kSecond, kOk, kOk, kOk, kOk, kOk, kOk};
  const std::array<double, 7> width{0.0, 9.1, 11.1, 12.2, 13.1, 14.9, 16.8};
  EXPECT_EQ(gate_widths_rt(status, width, 0.15, 9.0), 0.0);  // not a reference for the next
  EXPECT_EQ(status[1], kOk);
  for (std::size_t i = 2; i < 7; ++i) {
    EXPECT_EQ(status[i], RowStatus::kBadWidth) << i;
  }
  // By its own median (13.1) the merged rows would pass and the cable's own be refused.
  std::array<RowStatus, 7> own{kOk, kOk, kOk, kOk, kOk, kOk, kOk};
  const std::array<double, 7> merged{9.1, 11.1, 12.2, 13.1, 14.9, 16.8, 13.0};
  EXPECT_DOUBLE_EQ(gate_widths_rt(own, merged, 0.15, 9.0), 13.0);
  EXPECT_EQ(own[0], RowStatus::kBadWidth);
  EXPECT_EQ(own[3], kOk);
}

}  // namespace
}  // namespace linetrack::vision
