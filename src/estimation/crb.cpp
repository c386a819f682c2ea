#include "estimation/crb.h"

#include <cmath>

#include <Eigen/Eigenvalues>

#include "estimation/joint_solver.h"

namespace opmloc {

void CrbOptions::validate() const {
  // Beyond these bounds the numbers are no longer a magnetometer array's (and the
  // information matrix under- or overflows).
  if (!(noise_density > 0) || !(noise_density <= 1e-9)) throw InputError("noise_density: expected (0, 1e-9] T/sqrt(Hz)");
  if (!(window > 0) || !(window <= 1e5)) throw InputError("window: expected (0, 1e5] s");
  if (!(max_distance > 0) || !(max_distance <= 10)) throw InputError("max_distance: expected (0, 10] m");
}

MeasurementGraph design_graph(const Layout& truth, double variance, double max_distance) {
  MeasurementGraph g;
  std::vector<EmitterRef> sources;
  for (int i = 0; i < truth.num_sensors(); ++i)
    if (truth.sensors()[i].model.m() > 0) sources.push_back(EmitterRef::of(SensorIndex(i)));
  for (int k = 0; k < truth.num_sources(); ++k) sources.push_back(EmitterRef::of(SourceIndex(k)));
  for (int h = 0; h < truth.num_head_coils(); ++h) sources.push_back(EmitterRef::of(HeadCoilIndex(h)));
  for (const EmitterRef s : sources) {
    const Element& src = truth.element(s);
    for (int r = 0; r < truth.num_sensors(); ++r) {
      const Element& rcv = truth.sensors()[r];
      if ((s.is_sensor() && s.index == r) || rcv.model.n() == 0) continue;
      if ((rcv.pose.position - src.pose.position).norm() > max_distance) continue;
      Edge e;
      e.source = s;
      e.receiver = SensorIndex(r);
      e.n = rcv.model.n();
      e.m = src.model.m();
      e.measured = SmallVector::Zero(e.entries());
      e.offset = SmallVector::Zero(e.entries());
      e.noise = NoiseModel::from_covariance(Eigen::MatrixXd::Identity(e.entries(), e.entries()) * variance, e.entries());
      e.measurement = g.size();
      g.add(std::move(e));
    }
  }
  return g;
}

void rms_std(const std::vector<PoseEstimate>& s, double* rp, double* ro) {
  double sp = 0, so = 0;
  int n = 0;
  for (const auto& e : s) {
    if (!e.ok()) continue;
    sp += e.covariance.block<3, 3>(0, 0).trace();
    so += e.covariance.block<3, 3>(3, 3).trace();
    ++n;
  }
  *rp = n ? std::sqrt(sp / n) : 0.0;
  *ro = n ? std::sqrt(so / n) : 0.0;
}

namespace {

Eigen::VectorXd position_modes(const std::vector<PoseEstimate>& sensors, const NetworkCovariance& cov) {
  std::vector<SensorIndex> ok;
  for (size_t i = 0; i < sensors.size(); ++i)
    if (sensors[i].ok()) ok.push_back(SensorIndex(static_cast<int>(i)));
  if (ok.empty()) return {};
  const Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> eig(cov.positions(ok), Eigen::EigenvaluesOnly);
  if (eig.info() != Eigen::Success) return Eigen::VectorXd::Constant(3 * ok.size(), std::nan(""));
  return eig.eigenvalues().reverse().cwiseMax(0.0);  // round-off below 0 (a finite value stays one)
}

}  // namespace

CrbResult acquisition_crb(const Layout& truth, const MeasurementGraph& graph, const CrbOptions& o) {
  const Gauge gauge = choose_gauge(truth, graph, o.reference);
  ProblemOptions po;
  po.calibration = o.calibration;
  po.model = o.model;
  po.active = reachable_sensors(truth, graph, gauge);
  if (gauge.kind != GaugeKind::kFixedSources) po.held = gauge.held;
  po.trusted = o.trusted;
  po.distances = o.distances;
  NetworkState x = NetworkState::nominal(truth);
  x.chain = Eigen::VectorXd::Zero(graph.frequencies().empty() ? 0 : 1);
  const NetworkCovariance cov(truth, graph, po, x, gauge);
  CrbResult r;
  r.measurements = graph.size();
  r.gauge = gauge.describe(truth);
  r.sensors = estimates_of(truth, x, cov, o.calibration);
  r.head_coils = head_estimates_of(truth, x, cov);
  rms_std(r.sensors, &r.rms_position, &r.rms_orientation);
  double sa = 0, sg = 0, sh = 0;
  int na = 0, nh = 0;
  for (const auto& e : r.sensors) {
    if (!e.ok() || !e.calibration) continue;
    for (size_t k = 0; k < e.calibration->gains.size(); ++k) {
      sa += std::pow(e.calibration->sensing_axis_std[k], 2);
      sg += std::pow(e.calibration->gain_std[k] / e.calibration->gains[k], 2);
      ++na;
    }
  }
  for (const auto& h : r.head_coils)
    if (h.ok()) {
      sh += h.position_covariance.trace();
      ++nh;
    }
  r.rms_sensing_axis = na ? std::sqrt(sa / na) : 0.0;
  r.rms_gain = na ? std::sqrt(sg / na) : 0.0;
  r.rms_head_coil = nh ? std::sqrt(sh / nh) : 0.0;
  if (o.position_modes) r.position_modes = position_modes(r.sensors, cov);
  return r;
}

CrbResult layout_crb(const Layout& truth, const CrbOptions& o) {
  o.validate();
  const double sigma = o.noise_density / std::sqrt(o.window);
  const MeasurementGraph g = design_graph(truth, sigma * sigma, o.max_distance);
  return acquisition_crb(truth, g, o);
}

}  // namespace opmloc
