#include "acquisition/coupling_simulator.h"

#include <random>

namespace opmloc {

CouplingMatrix<double> element_coupling(const Element& src, const Element& rcv,
                                        FieldModel model) {
  const Pose ps = src.kind == ElementKind::kHeadCoil ? Pose{src.pose.position, Mat3d::Identity()} : src.pose;
  return coupling<double>(EmitterCoils::of(src.model), ReceiverAxes::physical(rcv.model, rcv.gains), ps.position, ps.R,
                          rcv.pose.position, rcv.pose.R, model);
}

std::unique_ptr<ClosedLoopNetwork> closed_loop_network(const Layout& L, FieldModel model) {
  bool closed = false;
  for (const auto& e : L.sensors()) closed = closed || e.model.feedback == Feedback::kClosedLoop;
  if (!closed) return nullptr;
  std::vector<EmitterCoils> coils;
  std::vector<ReceiverAxes> axes;
  std::vector<Pose> poses;
  std::vector<bool> fb;
  for (const auto& e : L.sensors()) {
    coils.push_back(EmitterCoils::of(e.model));
    axes.push_back(ReceiverAxes::physical(e.model, e.gains));
    poses.push_back(e.pose);
    fb.push_back(e.model.feedback == Feedback::kClosedLoop);
  }
  return std::make_unique<ClosedLoopNetwork>(coils, axes, poses, fb, model);
}

namespace {

// Couplings of one source to every receiver in range, on the array `P` as it is.
void add_source_couplings(const Layout& P, EmitterRef sr, const CouplingSimOptions& o, double sigma,
                          std::mt19937_64& rng, CouplingSet* set) {
  std::normal_distribution<double> gauss(0.0, 1.0);
  const std::unique_ptr<ClosedLoopNetwork> net = closed_loop_network(P, o.model);
  std::vector<ReceiverAxes> axes;
  std::vector<Pose> poses;
  for (const auto& e : P.sensors()) {
    axes.push_back(ReceiverAxes::physical(e.model, e.gains));
    poses.push_back(e.pose);
  }
  const Element* s = &P.element(sr);
  std::vector<Eigen::MatrixXd> closed;
  if (net) {
    const Pose pe = sr.is_head_coil() ? Pose{s->pose.position, Mat3d::Identity()} : s->pose;
    closed = closed_loop_readings(*net, EmitterCoils::of(s->model), pe, sr.is_sensor() ? sr.index : -1, axes, poses, o.model);
  }
  for (int ri = 0; ri < P.num_sensors(); ++ri) {
    const Element& r = P.sensors()[ri];
    if (&r == s || r.model.n() == 0) continue;
    if ((r.pose.position - s->pose.position).norm() > o.max_distance) continue;
    Measurement m;
    m.source = s->id;
    m.receiver = r.id;
    m.source_ref = sr;
    m.receiver_ref = SensorIndex(ri);
    m.coupling = net ? Eigen::MatrixXd(closed[ri]) : Eigen::MatrixXd(element_coupling(*s, r, o.model));
    if (sigma > 0) {
      for (int i = 0; i < m.coupling.rows(); ++i)
        for (int j = 0; j < m.coupling.cols(); ++j) m.coupling(i, j) += sigma * gauss(rng);
      m.covariance = Eigen::MatrixXd::Identity(m.coupling.size(), m.coupling.size()) * (sigma * sigma);
    }
    set->measurements.push_back(std::move(m));
  }
}

}  // namespace

void CouplingSimOptions::validate() const {
  if (!(max_distance > 0)) throw InputError("max_distance: must be positive");
  if (!(noise_density >= 0) || !(noise_density <= 1e-9)) throw InputError("noise_density: expected 0 to 1e-9 T/sqrt(Hz)");
  if (!(window > 0) || !(window <= 1e5)) throw InputError("window: expected (0, 1e5] s");
  if (!(max_distance <= 10)) throw InputError("max_distance: expected at most 10 m");
}

CouplingSet simulate_couplings(const Layout& truth, const CouplingSimOptions& o) {
  o.validate();
  std::mt19937_64 rng(o.seed);
  const double sigma = o.noise_density > 0 ? o.noise_density / std::sqrt(o.window) : 0.0;

  std::vector<EmitterRef> sources;
  for (int i = 0; i < truth.num_sensors(); ++i)
    if (truth.sensors()[i].model.m() > 0) sources.push_back(EmitterRef::of(SensorIndex(i)));
  for (int k = 0; k < truth.num_sources(); ++k) sources.push_back(EmitterRef::of(SourceIndex(k)));
  for (int h = 0; h < truth.num_head_coils(); ++h) sources.push_back(EmitterRef::of(HeadCoilIndex(h)));

  // With faults, the physical array at each source's emission: sources emit one after
  // the other (`window` each, in the order above), a move happens half-way unless timed.
  FaultSpec faults = o.faults;
  for (auto& m : faults.moves) {
    if (m.time == FaultSpec::Move::kAfterEmission)
      for (size_t k = 0; k < sources.size(); ++k)
        if (truth.element(sources[k]).id == m.id) m.time = (k + 1.0) * o.window;
    if (m.time < 0) m.time = 0.5 * sources.size() * o.window;
  }
  CouplingSet set;
  for (size_t k = 0; k < sources.size(); ++k) {
    const Layout P = faults.empty() ? Layout() : apply_faults(truth, faults, (k + 0.5) * o.window, o.seed);
    add_source_couplings(faults.empty() ? truth : P, sources[k], o, sigma, rng, &set);
  }
  return set;
}

}  // namespace opmloc
