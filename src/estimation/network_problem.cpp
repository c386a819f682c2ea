// opmloc/estimation/network_problem.cpp — the table of parameter blocks (which unknowns,
// their priors, where they sit in the tangent vector) and which edges a problem uses.
// The Fisher information and chi^2 are network_information.cpp, the Ceres adapter
// (manifolds, costs, the solve) network_ceres.cpp.
#include "estimation/network_problem.h"

#include <cmath>

namespace opmloc {

std::vector<double> calibration_priors(const Element& e, CalibrationLevel level) {
  const CalibrationLayout cl(e.model.n(), e.model.m());
  std::vector<double> s(cl.size(), 0.0);
  if (level == CalibrationLevel::kNone) return s;
  const Tolerances& t = e.model.tolerances;
  for (int i = 0; i < cl.n; ++i) s[cl.gain(i)] = t.gain;
  for (int j = 0; j < cl.m; ++j) s[cl.moment(j)] = t.moment;
  if (level == CalibrationLevel::kFull) {
    for (int i = 0; i < cl.n; ++i) s[cl.axis_tilt(i)] = s[cl.axis_tilt(i) + 1] = t.axis;
    for (int j = 0; j < cl.m; ++j) s[cl.coil_tilt(j)] = s[cl.coil_tilt(j) + 1] = t.coil_axis;
  }
  return s;
}

int ParameterIndex::calib(SensorIndex s, int k) const {
  if (s.value >= static_cast<int>(calib_.size()) || calib_[s.value].empty()) return -1;
  return calib_[s.value][k];
}

void ProblemOptions::validate() const {
  loss.validate();
  for (const DistancePrior& d : distances)
    if (d.a == d.b || !(d.distance > 0) || !std::isfinite(d.distance) || !(d.sigma > 0) || !std::isfinite(d.sigma))
      throw InputError("distances: expected two different sensors, a positive distance and a positive sigma");
}

namespace {

// The options' sensors against the layout's.
void check_sensors(const ProblemOptions& o, const Layout& L) {
  const auto sensor_ok = [&](SensorIndex s) { return s.valid() && s.value < L.num_sensors(); };
  if (!o.active.empty() && static_cast<int>(o.active.size()) != L.num_sensors())
    throw InputError("active: expected one flag per sensor of the layout");
  if (!o.head_active.empty() && static_cast<int>(o.head_active.size()) != L.num_head_coils())
    throw InputError("head_active: expected one flag per head coil of the layout");
  if (o.held.valid() && !sensor_ok(o.held)) throw InputError("held: not a sensor of the layout");
  for (SensorIndex t : o.trusted)
    if (!sensor_ok(t)) throw InputError("trusted: not a sensor of the layout");
  for (const DistancePrior& d : o.distances)
    if (!sensor_ok(d.a) || !sensor_ok(d.b)) throw InputError("distances: not a sensor of the layout");
}

}  // namespace

void SolveOptions::validate() const {
  if (max_iterations < 0) throw InputError("max_iterations: expected at least 0");
  if (num_threads < 1) throw InputError("num_threads: expected at least 1");
  if (!(hand_over_cost_change >= 0) || !std::isfinite(hand_over_cost_change))
    throw InputError("hand_over_cost_change: expected a finite value of at least 0");
}

NetworkProblem::NetworkProblem(const Layout& L, const MeasurementGraph& G, ProblemOptions o)
    : L_(L), G_(G), opt_(std::move(o)) {
  opt_.validate();
  check_sensors(opt_, L_);
  build_index();
}

bool NetworkProblem::uses(const Edge& e) const {
  if (!active(e.receiver)) return false;
  if (e.source.is_sensor()) return active(e.source.sensor());
  if (e.source.is_head_coil()) return index_.head(e.source.head_coil()) >= 0;
  return true;
}

double NetworkProblem::prior_sigma(SensorIndex s, int k) const { return prior_[s.value][k]; }
double NetworkProblem::head_moment_sigma(HeadCoilIndex h) const { return head_prior_[h.value]; }

const char* to_string(BlockKind kind) {
  switch (kind) {
    case BlockKind::kPose: return "pose";
    case BlockKind::kCalibration: return "calibration";
    case BlockKind::kHeadCoil: return "head_coil";
    case BlockKind::kHeadMoment: return "head_moment";
    case BlockKind::kChainCurvature: return "chain_curvature";
    case BlockKind::kReceiverCurvature: return "receiver_curvature";
  }
  return "?";
}

int ParameterBlock::free() const {
  int n = 0;
  for (int c : components) n += c >= 0;
  return n;
}

std::vector<int> ParameterIndex::add(BlockKind kind, int owner, std::vector<double> prior, bool held_without_prior) {
  ParameterBlock b{kind, owner, dim_, std::vector<int>(prior.size(), -1), std::move(prior)};
  for (size_t k = 0; k < b.components.size(); ++k)
    if (!held_without_prior || b.prior[k] > 0) b.components[k] = dim_++;
  if (b.free() > 0) blocks_.push_back(b);
  return b.components;
}

void NetworkProblem::build_index() {
  const int N = L_.num_sensors(), H = L_.num_head_coils();
  ParameterIndex& ix = index_;
  ix = ParameterIndex();
  ix.pose_.assign(N, -1);
  ix.calib_.assign(N, {});
  ix.head_.assign(H, -1);
  ix.head_moment_.assign(H, -1);
  prior_.assign(N, {});
  for (int i = 0; i < N; ++i)
    if (active(SensorIndex(i)) && !(opt_.held == SensorIndex(i)))
      ix.pose_[i] = ix.add(BlockKind::kPose, i, std::vector<double>(6, 0.0), false)[0];
  for (int i = 0; i < N; ++i) {
    prior_[i] = calibration_priors(L_.sensors()[i], opt_.calibration);
    for (const SensorIndex t : opt_.trusted)
      if (t == SensorIndex(i)) std::fill(prior_[i].begin(), prior_[i].end(), 0.0);
    ix.calib_[i].assign(prior_[i].size(), -1);
    if (active(SensorIndex(i))) ix.calib_[i] = ix.add(BlockKind::kCalibration, i, prior_[i], true);
  }
  std::vector<bool> measured(H, false);
  for (const Edge& e : G_.edges())
    if (e.source.is_head_coil() && active(e.receiver)) measured[e.source.index] = true;
  head_prior_.assign(H, 0.0);
  for (int h = 0; h < H; ++h) {
    if (!measured[h] || (!opt_.head_active.empty() && !opt_.head_active[h])) continue;
    ix.head_[h] = ix.add(BlockKind::kHeadCoil, h, std::vector<double>(kHeadTangent, 0.0), false)[0];
    const Tolerances& t = L_.head_coils()[h].model.tolerances;
    const double sm = t.moment > 0 ? t.moment : L_.default_model.tolerances.moment;
    if (opt_.calibration != CalibrationLevel::kNone && sm > 0) {
      head_prior_[h] = sm;
      ix.head_moment_[h] = ix.add(BlockKind::kHeadMoment, h, {sm}, true)[0];
    }
  }
  ix.chain_.clear();
  if (opt_.chain_gains && !G_.frequencies().empty())
    ix.chain_.push_back(ix.add(BlockKind::kChainCurvature, 0, {kChainCurvaturePrior}, true)[0]);
  ix.rcurv_.assign(N, -1);
  const auto& cp = G_.receiver_curvature_prior();
  for (int i = 0; i < N && opt_.chain_gains && !G_.frequencies().empty(); ++i)
    if (active(SensorIndex(i)) && i < static_cast<int>(cp.size()) && cp[i] > 0)
      ix.rcurv_[i] = ix.add(BlockKind::kReceiverCurvature, i, {cp[i]}, true)[0];
}

}  // namespace opmloc
