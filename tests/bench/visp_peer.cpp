#include "visp_peer.hpp"

#include <visp3/core/vpImage.h>
#include <visp3/me/vpMe.h>
#include <visp3/me/vpMeNurbs.h>

#include <algorithm>
#include <list>

namespace linetrack::bench {

struct VispPeer {
  vpImage<unsigned char> image;
  vpMe me;
  vpMeNurbs left;
  vpMeNurbs right;
};

VispPeer* visp_create(int width, int height) {
  auto* p = new VispPeer;
  p->image.resize(static_cast<unsigned>(height), static_cast<unsigned>(width));
  p->me.setRange(5);
  p->me.setPointsToTrack(60);
  p->me.setThreshold(2000);
  p->me.setSampleStep(4);
  p->left.setMe(&p->me);
  p->right.setMe(&p->me);
  p->left.setNbControlPoints(8);
  p->right.setNbControlPoints(8);
  return p;
}

void visp_init(VispPeer* p, const unsigned char* image,
               const std::vector<std::pair<double, double>>& left,
               const std::vector<std::pair<double, double>>& right) {
  std::copy(image, image + p->image.getSize(), p->image.bitmap);
  std::list<vpImagePoint> l;
  std::list<vpImagePoint> r;
  for (const auto& q : left) l.emplace_back(q.first, q.second);
  for (const auto& q : right) r.emplace_back(q.first, q.second);
  p->left.initTracking(p->image, l);
  p->right.initTracking(p->image, r);
}

void visp_track(VispPeer* p, const unsigned char* image) {
  std::copy(image, image + p->image.getSize(), p->image.bitmap);
  p->left.track(p->image);
  p->right.track(p->image);
}

static double crossing(vpMeNurbs& t, double row) {
  vpNurbs n = t.getNurbs();
  vpImagePoint prev = n.computeCurvePoint(0.0);
  for (int k = 1; k <= 400; ++k) {
    const vpImagePoint q = n.computeCurvePoint(k / 400.0);
    if ((prev.get_i() - row) * (q.get_i() - row) <= 0.0 && q.get_i() != prev.get_i()) {
      const double w = (row - prev.get_i()) / (q.get_i() - prev.get_i());
      return prev.get_j() + w * (q.get_j() - prev.get_j());
    }
    prev = q;
  }
  return -1.0;
}

double visp_center(VispPeer* p, double row) {
  const double a = crossing(p->left, row);
  const double b = crossing(p->right, row);
  return a >= 0 && b >= 0 ? 0.5 * (a + b) : -1.0;
}

void visp_destroy(VispPeer* p) { delete p; }

}  // namespace linetrack::bench
