#include "estimation/covariance.h"

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>
#include <stdexcept>

#include "math/dense.h"

namespace opmloc {

NetworkCovariance::NetworkCovariance(const Layout& L, const MeasurementGraph& graph, ProblemOptions opt,
                                     const NetworkState& x, const Gauge& gauge, bool partition)
    : L_(L), x_(x), gauge_(gauge), opt_(std::move(opt)), partition_(partition) {
  const int N = L.num_sensors(), H = L.num_head_coils();
  if (opt_.active.empty()) opt_.active.assign(N, true);
  if (opt_.head_active.empty()) opt_.head_active.assign(H, true);
  sensor_status_.assign(N, Status::kOk);
  for (int i = 0; i < N; ++i)
    if (!opt_.active[i]) sensor_status_[i] = Status::kUnreachable;
  head_status_.assign(H, Status::kUnreachable);
  for (int attempt = 0; attempt <= N + H; ++attempt) {
    if (opt_.held.valid() && !opt_.active[opt_.held.value]) {  // the held sensor was dropped
      opt_.held = SensorIndex();
      for (int i = 0; i < N && gauge_.kind == GaugeKind::kFitToNominal; ++i)
        if (opt_.active[i]) {
          opt_.held = SensorIndex(i);
          break;
        }
    }
    const NetworkProblem P(L, graph, opt_);
    index_ = P.index();
    for (int h = 0; h < H; ++h)
      if (index_.head(HeadCoilIndex(h)) >= 0) head_status_[h] = Status::kOk;
    if (index_.dimension() == 0) break;
    std::vector<int> bad_sensors, bad_heads;
    if (invert(P.information(x_), &bad_sensors, &bad_heads)) break;
    whole_ = false;
    for (int i : bad_sensors) {
      opt_.active[i] = false;
      sensor_status_[i] = Status::kUnderdetermined;
    }
    for (int h : bad_heads) {
      opt_.head_active[h] = false;
      head_status_[h] = Status::kUnderdetermined;
    }
    S_.resize(0, 0);
  }
  if (!partitioned_ && S_.rows() != index_.dimension()) {  // nothing could be inverted
    for (int i = 0; i < N; ++i)
      if (sensor_status_[i] == Status::kOk && index_.pose(SensorIndex(i)) >= 0) sensor_status_[i] = Status::kUnderdetermined;
    S_ = Eigen::MatrixXd::Zero(index_.dimension(), index_.dimension());
  }
  prepare_projection();
}

bool NetworkCovariance::invert(const Eigen::MatrixXd& F, std::vector<int>* bad_sensors,
                               std::vector<int>* bad_heads) {
  const int D = static_cast<int>(F.rows());
  if (invert_partitioned(F)) return true;
  // Scale to unit diagonal for a meaningful conditioning test (metres vs radians); in
  // place, the matrices of a calibrated helmet are large.
  const Eigen::VectorXd d = F.diagonal().cwiseMax(1e-300).cwiseSqrt().cwiseInverse();
  Eigen::MatrixXd Fs = F;
  Fs.array().colwise() *= d.array();
  Fs.array().rowwise() *= d.transpose().array();
  double rcond = 0;
  if (spd_inverse(&Fs, &rcond) && rcond > kSingularRcond) {
    Fs.array().colwise() *= d.array();
    Fs.array().rowwise() *= d.transpose().array();
    S_ = std::move(Fs);
    return true;
  }
  Fs = F;
  Fs.array().colwise() *= d.array();
  Fs.array().rowwise() *= d.transpose().array();
  (void)D;
  const Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> es(Fs);
  const double lmax = es.eigenvalues().maxCoeff();
  const int N = L_.num_sensors(), H = L_.num_head_coils();
  std::vector<double> ws(N, 0.0), wh(H, 0.0);
  for (int k = 0; k < F.rows(); ++k) {
    if (es.eigenvalues()(k) > 1e-12 * lmax) continue;
    const auto v = es.eigenvectors().col(k);
    for (int i = 0; i < N; ++i)
      if (index_.pose(SensorIndex(i)) >= 0) ws[i] += v.segment(index_.pose(SensorIndex(i)), 6).squaredNorm();
    for (int h = 0; h < H; ++h)
      if (index_.head(HeadCoilIndex(h)) >= 0) wh[h] += v.segment(index_.head(HeadCoilIndex(h)), 5).squaredNorm();
  }
  for (int i = 0; i < N; ++i)
    if (ws[i] > kNullWeight) bad_sensors->push_back(i);
  for (int h = 0; h < H; ++h)
    if (wh[h] > kNullWeight) bad_heads->push_back(h);
  if (bad_sensors->empty() && bad_heads->empty()) {  // spread-out null space: drop the worst one
    const auto is = std::max_element(ws.begin(), ws.end());
    const auto ih = std::max_element(wh.begin(), wh.end());
    if (ih != wh.end() && (is == ws.end() || *ih > *is)) bad_heads->push_back(static_cast<int>(ih - wh.begin()));
    else if (is != ws.end()) bad_sensors->push_back(static_cast<int>(is - ws.begin()));
  }
  return false;
}

void NetworkCovariance::prepare_projection() {
  const int N = L_.num_sensors(), H = L_.num_head_coils(), D = index_.dimension();
  has_held_ = false;
  int n_active = 0;
  for (int i = 0; i < N; ++i) n_active += active(SensorIndex(i));
  project_ = gauge_.kind == GaugeKind::kFitToNominal && n_active >= 3;
  if (!project_) return;
  G_ = Eigen::MatrixXd::Zero(D, 6);
  Mat6d Hm = Mat6d::Zero();
  for (int i = 0; i < N; ++i) {
    if (!active(SensorIndex(i))) continue;
    const Mat6d Gi = rigid_motion_basis(x_.pose[i].position);
    Hm += Gi.topRows<3>().transpose() * Gi.topRows<3>();
    const int o = index_.pose(SensorIndex(i));
    if (o >= 0) {
      G_.block<6, 6>(o, 0) = Gi;
    } else {
      G_held_ = Gi;
      has_held_ = true;
    }
  }
  for (int h = 0; h < H; ++h) {
    const int o = index_.head(HeadCoilIndex(h));
    if (o < 0) continue;
    G_.block<3, 6>(o, 0) = rigid_motion_basis(x_.head[h].position).topRows<3>();
    G_.block<2, 3>(o + 3, 3) = tangent_basis(x_.head[h].axis).transpose();
  }
  const Mat6d Hinv = Hm.inverse();
  AS_ = Eigen::MatrixXd::Zero(6, D);
  std::vector<std::pair<int, Eigen::Matrix<double, 6, 3>>> A;  // the non-zero column blocks of A
  for (int i = 0; i < N; ++i) {
    const int o = index_.pose(SensorIndex(i));
    if (o < 0 || !active(SensorIndex(i))) continue;
    const Eigen::Matrix<double, 6, 3> Ai = Hinv * G_.block<3, 6>(o, 0).transpose();
    A.emplace_back(o, Ai);
    AS_.noalias() += Ai * rows(o, 3);
  }
  ASA_.setZero();
  for (const auto& [o, Ai] : A) ASA_.noalias() += AS_.middleCols(o, 3) * Ai.transpose();
}

void NetworkCovariance::inflate(double k, const Eigen::MatrixXd& extra) {
  inflated_ = true;
  if (partitioned_) {
    if (extra.size() > 0) throw std::logic_error("NetworkCovariance::inflate: a model-error term on a partitioned inverse");
    part_.kept_block *= k;
    for (auto& c : part_.cross) c *= k;
    for (auto& g : part_.group_block) g *= k;
  } else {
    S_ *= k;
    if (extra.rows() == S_.rows()) S_ += extra;
  }
  prepare_projection();
}

const Eigen::MatrixXd& NetworkCovariance::unprojected() const {
  if (partitioned_) throw std::logic_error("NetworkCovariance::unprojected: the inverse was partitioned");
  return S_;
}

Eigen::VectorXd NetworkCovariance::unprojected_diagonal() const {
  if (!partitioned_) return S_.diagonal();
  Eigen::VectorXd d(index_.dimension());
  for (int i = 0; i < d.size(); ++i) d(i) = entry(i, i);
  return d;
}

// Each active receiver's own components: its gains and axis tilts (CalibrationLayout)
// and its gain curvature. No edge holds two receivers, so F between groups is zero
// (checked before use).
std::vector<std::vector<int>> NetworkCovariance::receiver_groups() const {
  std::vector<std::vector<int>> groups;
  if (opt_.calibration == CalibrationLevel::kNone) return groups;
  for (int i = 0; i < L_.num_sensors(); ++i) {
    const SensorIndex s(i);
    const CalibrationLayout cl(L_.sensor(s).model.n(), L_.sensor(s).model.m());
    const std::vector<int>& comp = index_.calib_components(s);
    std::vector<int> g;
    auto add = [&](int k) {
      if (k >= 0 && k < static_cast<int>(comp.size()) && comp[k] >= 0) g.push_back(comp[k]);
    };
    for (int a = 0; a < cl.n; ++a) {
      add(cl.gain(a));
      add(cl.axis_tilt(a));
      add(cl.axis_tilt(a) + 1);
    }
    if (index_.receiver_curvature(s) >= 0) g.push_back(index_.receiver_curvature(s));
    if (!g.empty()) groups.push_back(std::move(g));
  }
  return groups;
}

// The partitioned inverse (conditioning tested at unit diagonal, as in invert()); false
// (nothing stored) when there is no such structure or it is not well conditioned: the dense path
// then decides, and names what is degenerate.
bool NetworkCovariance::invert_partitioned(const Eigen::MatrixXd& F) {
  partitioned_ = false;
  if (!partition_) return false;
  const std::vector<std::vector<int>> groups = receiver_groups();
  if (groups.empty() || !groups_decoupled(F, groups)) return false;
  double rcond = 0;
  if (!partitioned_spd_inverse(F, groups, &part_, &rcond) || rcond <= kSingularRcond) return false;
  group_of_.assign(F.rows(), -1);
  row_in_.assign(F.rows(), -1);
  for (size_t k = 0; k < part_.kept.size(); ++k) row_in_[part_.kept[k]] = static_cast<int>(k);
  for (size_t g = 0; g < groups.size(); ++g)
    for (size_t k = 0; k < groups[g].size(); ++k) {
      group_of_[groups[g][k]] = static_cast<int>(g);
      row_in_[groups[g][k]] = static_cast<int>(k);
    }
  S_.resize(0, 0);
  partitioned_ = true;
  return true;
}

// Dense: S g. Partitioned: from the inverse's blocks and the groups' factors (dense.h).
Eigen::VectorXd NetworkCovariance::solve(const Eigen::VectorXd& g) const {
  if (!inverted_whole() || g.size() != index_.dimension())
    throw std::logic_error("NetworkCovariance::solve: F was not inverted whole, or g has another size");
  return partitioned_ ? partitioned_solve(part_, g) : Eigen::VectorXd(S_ * g);
}

double NetworkCovariance::entry(int i, int j) const {
  if (!partitioned_) return S_(i, j);
  const int gi = group_of_[i], gj = group_of_[j];
  if (gi < 0 && gj < 0) return part_.kept_block(row_in_[i], row_in_[j]);
  if (gi < 0) return part_.cross[gj](row_in_[i], row_in_[j]);
  if (gj < 0) return part_.cross[gi](row_in_[j], row_in_[i]);
  if (gi != gj) throw std::logic_error("NetworkCovariance: the covariance between two receivers is not formed");
  return part_.group_block[gi](row_in_[i], row_in_[j]);
}

Eigen::MatrixXd NetworkCovariance::rows(int first, int count) const {
  if (!partitioned_) return S_.middleRows(first, count);
  Eigen::MatrixXd R(count, index_.dimension());
  for (int a = 0; a < count; ++a)
    for (int j = 0; j < index_.dimension(); ++j) R(a, j) = entry(first + a, j);
  return R;
}

Eigen::MatrixXd NetworkCovariance::gauge_rows(const std::vector<int>& rows) const {
  const int D = index_.dimension();
  Eigen::MatrixXd G(rows.size(), 6);
  for (size_t a = 0; a < rows.size(); ++a)
    if (rows[a] < 0) G.row(a).setZero();
    else if (rows[a] < D) G.row(a) = G_.row(rows[a]);
    else G.row(a) = G_held_.row(rows[a] - D);
  return G;
}

Eigen::MatrixXd NetworkCovariance::block(const std::vector<int>& r, const std::vector<int>& c) const {
  const int D = index_.dimension();
  Eigen::MatrixXd B = Eigen::MatrixXd::Zero(r.size(), c.size());
  for (size_t a = 0; a < r.size(); ++a)
    for (size_t b = 0; b < c.size(); ++b)
      if (r[a] >= 0 && r[a] < D && c[b] >= 0 && c[b] < D) B(a, b) = entry(r[a], c[b]);
  if (!project_) return B;
  auto as_cols = [&](const std::vector<int>& idx) {
    Eigen::MatrixXd X = Eigen::MatrixXd::Zero(6, idx.size());
    for (size_t k = 0; k < idx.size(); ++k)
      if (idx[k] >= 0 && idx[k] < D) X.col(k) = AS_.col(idx[k]);
    return X;
  };
  const Eigen::MatrixXd Gr = gauge_rows(r), Gc = gauge_rows(c);
  const Eigen::MatrixXd Xr = as_cols(r), Xc = as_cols(c);
  B += -Gr * Xc - Xr.transpose() * Gc.transpose() + Gr * ASA_ * Gc.transpose();
  return B;
}

std::vector<int> NetworkCovariance::pose_rows(SensorIndex s) const {
  std::vector<int> rows(6);
  const int o = index_.pose(s);
  for (int k = 0; k < 6; ++k) rows[k] = o >= 0 ? o + k : index_.dimension() + k;  // held: virtual rows
  return rows;
}

Mat6d NetworkCovariance::pose(SensorIndex s) const {
  if (!active(s)) return Mat6d::Zero();
  const std::vector<int> r = pose_rows(s);
  const Mat6d C = block(r, r);
  return 0.5 * (C + C.transpose());
}

Eigen::MatrixXd NetworkCovariance::positions(const std::vector<SensorIndex>& sensors) const {
  std::vector<int> r;
  for (SensorIndex s : sensors) {
    const std::vector<int> p = pose_rows(s);
    for (int k = 0; k < 3; ++k) r.push_back(active(s) ? p[k] : -1);
  }
  const Eigen::MatrixXd C = block(r, r);
  return 0.5 * (C + C.transpose());
}

Eigen::MatrixXd NetworkCovariance::pose_and_calibration(SensorIndex s) const {
  std::vector<int> r = pose_rows(s);
  for (int k : index_.calib_components(s)) r.push_back(k >= 0 ? k : -1);
  if (!active(s)) return Eigen::MatrixXd::Zero(r.size(), r.size());
  const Eigen::MatrixXd C = block(r, r);
  return 0.5 * (C + C.transpose());
}

Eigen::MatrixXd NetworkCovariance::head_coil(HeadCoilIndex h) const {
  const int o = index_.head(h);
  std::vector<int> r;
  for (int k = 0; k < 5; ++k) r.push_back(o >= 0 ? o + k : -1);
  r.push_back(index_.head_moment(h));
  if (o < 0) return Eigen::MatrixXd::Zero(6, 6);
  const Eigen::MatrixXd C = block(r, r);
  return 0.5 * (C + C.transpose());
}

}  // namespace opmloc
