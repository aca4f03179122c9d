#pragma once
// The ViSP peer behind a plain interface: ViSP 3.5's headers do not compile as C++20, so
// visp_peer.cpp is built as C++17 and the benchmark (C++20) only sees this.
#include <utility>
#include <vector>

namespace linetrack::bench {

struct VispPeer;
VispPeer* visp_create(int width, int height);
/// Starts two moving-edge NURBS trackers on the line's edges: points (row, column).
void visp_init(VispPeer* p, const unsigned char* image,
               const std::vector<std::pair<double, double>>& left,
               const std::vector<std::pair<double, double>>& right);
void visp_track(VispPeer* p, const unsigned char* image);
/// Mean of the two edges' columns in @p row, or -1 when a curve does not cross it.
double visp_center(VispPeer* p, double row);
void visp_destroy(VispPeer* p);

}  // namespace linetrack::bench
