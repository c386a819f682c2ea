#include "estimation/head_coils.h"

#include <Eigen/Dense>

#include "physics/loop_field.h"

namespace opmloc {

namespace {

// One head coil's data: per edge the sensor's (gain-scaled) axes in the layout frame, its
// cell position, the measured column and its whitening (diagonal approximation).
struct CoilData {
  std::vector<Eigen::Matrix3d> A;  // rows: gain * axis (layout frame); n <= 3 rows used
  std::vector<int> n;
  std::vector<Vec3d> r;
  std::vector<Eigen::Vector3d> c, w;
};

// Cost of the best moment at p: sum of squared whitened residuals of c_i = A_i D(r_i - p) m.
double cost_at(const CoilData& d, const Vec3d& p, Vec3d* m_out) {
  Eigen::Matrix3d N = Eigen::Matrix3d::Zero();
  Eigen::Vector3d b = Eigen::Vector3d::Zero();
  double cc = 0;
  std::vector<Eigen::Matrix3d> G(d.r.size());
  for (size_t k = 0; k < d.r.size(); ++k) {
    const Vec3d x = d.r[k] - p;
    const double r2 = x.squaredNorm(), r = std::sqrt(r2);
    // Dipole field tensor: B = mu0 / (4 pi r^3) (3 xh xh^T - I) m.
    const Eigen::Matrix3d D = (kMu0 / (4 * kPi * r2 * r)) * (3.0 * x * x.transpose() / r2 - Eigen::Matrix3d::Identity());
    G[k] = d.A[k] * D;
    for (int a = 0; a < d.n[k]; ++a) {
      const Eigen::RowVector3d g = d.w[k](a) * G[k].row(a);
      N += g.transpose() * g;
      b += g.transpose() * (d.w[k](a) * d.c[k](a));
      cc += std::pow(d.w[k](a) * d.c[k](a), 2);
    }
  }
  const Eigen::Vector3d m = N.ldlt().solve(b);
  if (m_out) *m_out = m;
  return cc - m.dot(b);
}

Vec3d grid_search(const CoilData& d, const Vec3d& centre, double radius, double step, Vec3d* m) {
  Vec3d best = centre;
  double bv = 1e300;
  const int k = static_cast<int>(std::round(radius / step));
  for (int i = -k; i <= k; ++i)
    for (int j = -k; j <= k; ++j)
      for (int l = -k; l <= k; ++l) {
        const Vec3d p = centre + step * Vec3d(i, j, l);
        bool clear = true;  // never on top of a sensor's cell
        for (const Vec3d& r : d.r) clear = clear && (r - p).norm() > 2e-3;
        if (!clear) continue;
        const double v = cost_at(d, p, nullptr);
        if (v < bv) {
          bv = v;
          best = p;
        }
      }
  cost_at(d, best, m);
  return best;
}

}  // namespace

std::vector<HeadCoilState> initial_head_coils(const Layout& L, const MeasurementGraph& graph,
                                              const std::vector<Pose>& poses) {
  std::vector<HeadCoilState> out = NetworkState::nominal(L).head;
  std::vector<CoilData> data(L.num_head_coils());
  for (const Edge& e : graph.edges()) {
    if (!e.source.is_head_coil()) continue;
    CoilData& d = data[e.source.index];
    const Element& s = L.sensor(e.receiver);
    Eigen::Matrix3d A = Eigen::Matrix3d::Zero();
    Eigen::Vector3d c = Eigen::Vector3d::Zero(), w = Eigen::Vector3d::Zero();
    const SmallMatrix& W = e.noise.whitener();
    for (int a = 0; a < e.n; ++a) {
      A.row(a) = s.gains[a] * (poses[e.receiver.value].R * s.model.measure_axes[a]).transpose();
      c(a) = e.measured(a) - e.offset(a);
      w(a) = W.cols() > a ? W.col(a).norm() : 0.0;
    }
    // The point dipole misses the loop's field by a fraction ~ (radius / distance)^2 and
    // the sensors' start poses are off too: weigh with that model error, not only noise.
    for (int a = 0; a < e.n; ++a)
      if (w(a) > 0) w(a) = 1.0 / std::sqrt(1.0 / (w(a) * w(a)) + std::pow(kHeadCoilModelError * c.norm(), 2));
    d.A.push_back(A);
    d.n.push_back(e.n);
    d.r.push_back(poses[e.receiver.value].position);
    d.c.push_back(c);
    d.w.push_back(w);
  }
  for (int h = 0; h < L.num_head_coils(); ++h) {
    if (data[h].r.size() < 2) continue;
    Vec3d m;
    const Vec3d guess = L.head_coils()[h].pose.position;
    const Vec3d coarse = grid_search(data[h], guess, kHeadCoilSearchRadius, kHeadCoilCoarseStep, &m);
    const Vec3d fine = grid_search(data[h], coarse, kHeadCoilCoarseStep, kHeadCoilFineStep, &m);
    out[h].position = fine;
    if (m.norm() > 0) out[h].axis = m.normalized() * (L.head_coils()[h].model.coils[0].current > 0 ? 1.0 : -1.0);
  }
  return out;
}

std::optional<SE3> device_to_head(const std::vector<HeadCoilEstimate>& coils) {
  const HeadCoilEstimate *nas = nullptr, *lpa = nullptr, *rpa = nullptr;
  for (const auto& c : coils) {
    if (!c.ok()) continue;
    if (c.label == Fiducial::kNasion) nas = &c;
    if (c.label == Fiducial::kLpa) lpa = &c;
    if (c.label == Fiducial::kRpa) rpa = &c;
  }
  if (!nas || !lpa || !rpa) return std::nullopt;
  return head_frame(nas->position, lpa->position, rpa->position);
}

}  // namespace opmloc
