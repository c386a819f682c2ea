#include "estimation/joint_solver.h"
#include "io/option_checks.h"

#include <chrono>
#include <optional>

#include "estimation/closed_loop_terms.h"
#include "physics/coupling_jacobian.h"
#include "physics/se3.h"
#include "math/stage_timer.h"

namespace opmloc {

void JointOptions::validate() const {
  loss.validate();
  check_count(max_iterations, 0, 100000, "max_iterations");
  check_count(num_threads, 1, 1024, "num_threads");
  check_count(max_closed_loop_passes, 0, 1000, "max_closed_loop_passes");
  check_count(hand_over_dimension, -1, 1 << 30, "hand_over_dimension");
  if (!initial_valid.empty() && initial_valid.size() != initial.size())
    throw InputError("initial_valid: one flag per initial pose expected");
  for (const DistancePrior& d : distances) {
    check_range(d.distance, 0.0, 100.0, "distances: distance", LowBound::kOpen);
    check_range(d.sigma, 0.0, 100.0, "distances: sigma", LowBound::kOpen);
  }
}

namespace {

NetworkState initial_state(const Layout& L, const JointOptions& opt, const Gauge& gauge, int graph_frequencies) {
  NetworkState x = NetworkState::nominal(L);
  for (int i = 0; i < L.num_sensors(); ++i) {
    const bool use = !opt.initial.empty() && (opt.initial_valid.empty() || opt.initial_valid[i]);
    if (use) x.pose[i] = opt.initial[i];
  }
  if (gauge.kind == GaugeKind::kReference) x.pose[gauge.held.value] = L.sensor(gauge.held).pose;
  if (!opt.initial_head.empty()) x.head = opt.initial_head;
  x.chain = Eigen::VectorXd::Zero(graph_frequencies > 0 ? 1 : 0);
  return x;
}

void check_priors(const Layout& L, const JointOptions& opt) {
  if (opt.calibration == CalibrationLevel::kNone) return;
  for (const auto& e : L.sensors())
    if (e.model.tolerances.any()) return;
  throw InputError("layout: sensor_model.tolerances: a calibration needs the tolerances of the sensors "
                   "(the priors of the calibration); none are given");
}

ProblemOptions problem_options(const JointOptions& opt, const Gauge& gauge, std::vector<bool> active) {
  ProblemOptions po;
  po.calibration = opt.calibration;
  po.model = opt.model;
  po.active = std::move(active);
  if (gauge.kind != GaugeKind::kFixedSources) po.held = gauge.held;
  po.trusted = opt.trusted;
  po.distances = opt.distances;
  po.loss = opt.loss;
  return po;
}

// Residuals the priors add (each free component with a prior, each distance): the dof count.
int prior_components(const NetworkProblem& P) {
  int n = static_cast<int>(P.options().distances.size());
  for (const ParameterBlock& b : P.index().blocks())
    for (size_t k = 0; k < b.components.size(); ++k) n += b.components[k] >= 0 && b.prior[k] > 0;
  return n;
}

JointSummary summarize(const NetworkProblem& P, const NetworkState& x, const SolveReport& rep,
                       const Gauge& gauge) {
  JointSummary s;
  s.termination = rep.termination;
  s.usable = rep.usable;
  s.initial_cost = rep.initial_cost;
  s.final_cost = rep.final_cost;
  s.iterations = rep.iterations;
  s.chi2 = P.chi2(x, &s.residuals);
  s.parameters = P.index().dimension();
  // Priors add one residual per constrained component: they do not consume dof.
  s.dof = s.residuals - s.parameters + prior_components(P);
  s.chi2_per_dof = s.dof > 0 ? s.chi2 / s.dof : 0.0;
  s.unit_weights = P.graph().unit_weights();
  s.gauge = gauge.describe(P.layout());
  return s;
}

CalibrationEstimate calibration_of(const Element& e, const Pose& pose, const Eigen::VectorXd& c,
                                   const Eigen::MatrixXd& C) {
  // C: covariance of (pose 6, calibration components) of this sensor.
  const CalibrationLayout cl(e.model.n(), e.model.m());
  const ReceiverAxes ax = sensor_axes(e, c.data());
  const EmitterCoils co = sensor_coils(e, c.data());
  CalibrationEstimate out;
  for (int i = 0; i < cl.n; ++i) {
    const int g = 6 + cl.gain(i), t = 6 + cl.axis_tilt(i);
    out.gains.push_back(ax.gain[i]);
    out.gain_std.push_back(e.gains[i] * std::sqrt(std::max(0.0, C(g, g))));
    const Vec3d v = pose.R * ax.axis[i];
    out.sensing_axes.push_back(v);
    // dv = -[v]x dth - R [a]x J_l(E t) E dt: the direction's covariance, trace = mean square angle.
    const Eigen::Matrix<double, 3, 2> E = tangent_basis(e.model.measure_axes[i]);
    const Vec3d w = E * Eigen::Vector2d(c(cl.axis_tilt(i)), c(cl.axis_tilt(i) + 1));
    Eigen::Matrix<double, 3, 5> J;
    J.leftCols<3>() = -hat(v);
    J.rightCols<2>() = -pose.R * hat(ax.axis[i]) * so3_left_jacobian(w) * E;
    std::vector<int> idx = {3, 4, 5, t, t + 1};
    const Eigen::Matrix<double, 5, 5> Cs = C(idx, idx);
    out.sensing_axis_std.push_back(std::sqrt(std::max(0.0, (J * Cs * J.transpose()).trace())));
  }
  for (int j = 0; j < cl.m; ++j) {
    const double M0 = e.model.coils[j].dipole_moment();
    const Vec3d v = pose.R * co.coil[j].axis;
    out.coil_moments.push_back(M0 * co.scale[j] * v);
    const int k = 6 + cl.moment(j), t = 6 + cl.coil_tilt(j);
    out.moment_std.push_back(M0 * std::sqrt(std::max(0.0, C(k, k))));
    const Eigen::Matrix<double, 3, 2> E = tangent_basis(e.model.coils[j].axis);
    const Vec3d w = E * Eigen::Vector2d(c(cl.coil_tilt(j)), c(cl.coil_tilt(j) + 1));
    Eigen::Matrix<double, 3, 5> J;
    J.leftCols<3>() = -hat(v);
    J.rightCols<2>() = -pose.R * hat(co.coil[j].axis) * so3_left_jacobian(w) * E;
    std::vector<int> idx = {3, 4, 5, t, t + 1};
    const Eigen::Matrix<double, 5, 5> Cs = C(idx, idx);
    out.coil_axis_std.push_back(std::sqrt(std::max(0.0, (J * Cs * J.transpose()).trace())));
  }
  return out;
}

double rms_position_std(const std::vector<PoseEstimate>& est) {
  double s = 0;
  int n = 0;
  for (const auto& e : est)
    if (e.ok()) {
      s += e.covariance.block<3, 3>(0, 0).trace();
      ++n;
    }
  return n ? std::sqrt(s / n) : 0.0;
}

// The position bound of the same problem with the calibration known (held at x).
double known_calibration_bound(const Layout& L, const MeasurementGraph& graph, ProblemOptions po,
                               const NetworkState& x, const Gauge& gauge) {
  po.calibration = CalibrationLevel::kNone;
  const NetworkCovariance cov(L, graph, po, x, gauge);
  double s = 0;
  int n = 0;
  for (int i = 0; i < L.num_sensors(); ++i)
    if (cov.active(SensorIndex(i))) {
      s += cov.pose(SensorIndex(i)).block<3, 3>(0, 0).trace();
      ++n;
    }
  return n ? std::sqrt(s / n) : 0.0;
}

// Degrees of freedom of chi^2 with priors: residuals - trace(F_data S), the components
// the measurements determine (a component fixed by its prior consumes none).
void effective_dof(const NetworkProblem& P, const NetworkCovariance& cov, JointSummary* s) {
  const Eigen::VectorXd S = cov.unprojected_diagonal();
  if (S.size() != P.index().dimension() || S.size() == 0) return;
  const Eigen::VectorXd prior = P.prior_information();
  const double determined = S.size() - prior.dot(S);
  s->dof = static_cast<int>(std::lround(s->residuals - determined)) + static_cast<int>(P.options().distances.size());
  s->chi2_per_dof = s->dof > 0 ? s->chi2 / s->dof : 0.0;
}

// Consistency test; when the fit is inconsistent, the covariance covers the model error.
void account_for_model_error(const Layout& L, const MeasurementGraph& graph, ProblemOptions po,
                             const NetworkState& x, NetworkCovariance* cov, JointSummary* s) {
  for (int i = 0; i < L.num_sensors(); ++i) po.active[i] = cov->active(SensorIndex(i));
  const NetworkProblem P(L, graph, po);
  if (P.index().dimension() != cov->index().dimension()) return;  // (degenerate drops changed it)
  const Consistency c = test_consistency(P, x, s->dof);
  s->chi2_quantile = c.quantile;
  s->model_mismatch = c.mismatch;
  for (const auto& [id, v] : c.worst) s->worst.emplace_back(L.sensor(id).id, v);
  if (!c.mismatch) return;
  s->inflation = std::max(1.0, s->chi2_per_dof);
  s->model_error = "chi2";
  Eigen::MatrixXd extra;
  if (po.calibration == CalibrationLevel::kNone) {
    extra = calibration_error_covariance(P, x, cov->unprojected());
    if (extra.size() > 0 && extra.norm() > 0) s->model_error = "chi2+calibration_tolerances";
  }
  cov->inflate(s->inflation, extra);
}

}  // namespace

void transform_result(const SE3& T, JointResult* r) {
  transform_estimates(T, &r->sensors);
  for (auto& h : r->head_coils) {
    if (!h.ok()) continue;
    h.position = T.apply(h.position);
    h.axis = T.R * h.axis;
    h.position_covariance = T.R * h.position_covariance * T.R.transpose();
  }
  r->to_output = T.compose(r->to_output);
}

std::vector<PoseEstimate> estimates_of(const Layout& L, const NetworkState& x, const NetworkCovariance& cov,
                                       CalibrationLevel level) {
  std::vector<PoseEstimate> out;
  for (int i = 0; i < L.num_sensors(); ++i) {
    const SensorIndex s(i);
    PoseEstimate e;
    e.id = L.sensor(s).id;
    e.channels = L.sensor(s).channels;
    e.status = cov.sensor_status(s);
    e.pose = x.pose[i];
    if (e.ok()) {
      e.covariance = cov.pose(s);
      if (level != CalibrationLevel::kNone)
        e.calibration = calibration_of(L.sensor(s), x.pose[i], x.calib[i], cov.pose_and_calibration(s));
    }
    out.push_back(std::move(e));
  }
  return out;
}

std::vector<HeadCoilEstimate> head_estimates_of(const Layout& L, const NetworkState& x,
                                                const NetworkCovariance& cov) {
  std::vector<HeadCoilEstimate> out;
  for (int h = 0; h < L.num_head_coils(); ++h) {
    const HeadCoilIndex hi(h);
    HeadCoilEstimate e;
    e.id = L.head_coil(hi).id;
    e.label = L.head_coil(hi).label;
    e.status = cov.head_status(hi);
    e.position = x.head[h].position;
    e.axis = x.head[h].axis;
    e.moment = L.head_coil(hi).model.coils[0].dipole_moment() * (1.0 + x.head[h].moment_error);
    if (e.ok()) e.position_covariance = cov.head_coil(hi).topLeftCorner<3, 3>();
    out.push_back(e);
  }
  return out;
}

Layout calibrated_layout_of(const Layout& L, const JointResult& r) {
  Layout out = calibrated_layout(L, r.state);
  auto rms = [](const std::vector<double>& v, const std::vector<double>* ref) {
    double s = 0;
    for (size_t k = 0; k < v.size(); ++k) s += std::pow(ref ? v[k] / (*ref)[k] : v[k], 2);
    return v.empty() ? 0.0 : std::sqrt(s / v.size());
  };
  for (int i = 0; i < out.num_sensors(); ++i) {
    const PoseEstimate& e = r.sensors[i];
    if (!e.ok() || !e.calibration) continue;
    const CalibrationEstimate& c = *e.calibration;
    std::vector<double> moments;
    for (const auto& m : c.coil_moments) moments.push_back(m.norm());
    Tolerances t;
    t.gain = rms(c.gain_std, &c.gains);
    t.moment = rms(c.moment_std, &moments);
    t.axis = rms(c.sensing_axis_std, nullptr) / std::sqrt(2.0);  // per perpendicular component
    t.coil_axis = rms(c.coil_axis_std, nullptr) / std::sqrt(2.0);
    const Tolerances& prior = L.sensors()[i].model.tolerances;
    if (r.calibration != CalibrationLevel::kFull) {  // tilts not estimated: as uncertain as before
      t.axis = prior.axis;
      t.coil_axis = prior.coil_axis;
    }
    if (prior.axis == 0) t.axis = 0;
    if (prior.coil_axis == 0) t.coil_axis = 0;
    if (prior.gain == 0) t.gain = 0;
    if (prior.moment == 0) t.moment = 0;
    out.model_mut(EmitterRef::of(SensorIndex(i))).tolerances = t;
  }
  for (int h = 0; h < out.num_head_coils(); ++h)
    if (r.head_coils[h].ok()) out.set_pose(EmitterRef::of(HeadCoilIndex(h)), Pose{r.head_coils[h].position, Mat3d::Identity()});
  return out;
}

namespace {

// Every free sensor's body frame to where its priors prefer it (recentre_body_frame). The
// held sensor's pose is the gauge: there the rest of the network turns instead, about it,
// by the rotation its own directions take (none with fixed sources: they fix the frame).
void recentre_frames(const NetworkProblem& P, NetworkState* x) {
  const Layout& L = P.layout();
  for (int i = 0; i < L.num_sensors(); ++i) {
    const SensorIndex s(i);
    if (!P.active(s) || x->calib[i].size() == 0) continue;
    const bool free_pose = P.index().pose(s) >= 0;
    if (!free_pose && L.num_sources() > 0) continue;
    std::vector<double> sigma(x->calib[i].size());
    for (size_t k = 0; k < sigma.size(); ++k) sigma[k] = P.prior_sigma(s, static_cast<int>(k));
    const Mat3d Q = recentre_body_frame(L.sensor(s), sigma, &x->calib[i]);
    if (free_pose) {
      x->pose[i].R = x->pose[i].R * Q;
      continue;
    }
    const Mat3d G = x->pose[i].R * Q.transpose() * x->pose[i].R.transpose();
    const Vec3d c = x->pose[i].position;
    for (int k = 0; k < L.num_sensors(); ++k) {
      if (k == i) continue;
      x->pose[k].position = c + G * (x->pose[k].position - c);
      x->pose[k].R = G * x->pose[k].R;
    }
    for (auto& h : x->head) {
      h.position = c + G * (h.position - c);
      h.axis = G * h.axis;
    }
  }
}

// One solve; with free tilts, in rounds of kRoundIterations with recentre_frames between
// them, until a round converges or the iterations are spent: at high SNR a single
// Levenberg–Marquardt run crawls along those curved, prior-determined valleys for hundreds
// of iterations (128 sensors at 20 fT/sqrt(Hz): 100 iterations, not converged).
SolveReport solve_recentred(const NetworkProblem& P, const SolveOptions& so, NetworkState* x) {
  constexpr int kRoundIterations = 10;
  if (P.options().calibration != CalibrationLevel::kFull) return P.solve(x, so);
  SolveReport total;
  total.initial_cost = -1;
  for (int used = 0;;) {
    SolveOptions round = so;
    round.max_iterations = std::min(kRoundIterations, std::max(0, so.max_iterations - used));
    const SolveReport rep = P.solve(x, round);
    if (total.initial_cost < 0) total.initial_cost = rep.initial_cost;
    used += rep.iterations;
    total = SolveReport{rep.termination, rep.usable, total.initial_cost, rep.final_cost, used, rep.handed_over};
    if (!rep.usable || rep.handed_over || rep.iterations < round.max_iterations) return total;
    if (used >= so.max_iterations) {  // the last round's message would count its own iterations only
      total.termination = "NO_CONVERGENCE: maximum number of iterations reached (" + std::to_string(used) + ", in rounds of " +
                          std::to_string(kRoundIterations) + ")";
      return total;
    }
    recentre_frames(P, x);
  }
}

// Solves; with closed-loop sensors, re-evaluates the feedback terms at the solution and
// solves again until they stop changing (kClosedLoopTolerance, sigma units).
SolveReport solve_with_feedback(const Layout& L, MeasurementGraph* graph, const ProblemOptions& po,
                                const SolveOptions& so, int max_passes, NetworkState* x, int* passes) {
  constexpr double kClosedLoopTolerance = 1e-4;
  const bool closed = any_closed_loop(L);
  SolveReport rep;
  int iterations = 0;
  double initial = -1;
  *passes = 0;
  for (int pass = 0; pass < (closed ? std::max(1, max_passes) : 1); ++pass) {
    const double change = closed ? update_closed_loop_offsets(L, *x, po.model, graph) : 0.0;
    if (pass > 0 && change < kClosedLoopTolerance) break;
    rep = solve_recentred(NetworkProblem(L, *graph, po), so, x);
    if (initial < 0) initial = rep.initial_cost;
    iterations += rep.iterations;
    ++*passes;
  }
  if (closed) update_closed_loop_offsets(L, *x, po.model, graph);  // the offsets of the estimate
  rep.iterations = iterations;
  rep.initial_cost = initial;
  return rep;
}

// A solve large enough that one factorization costs more than a few gradient
// evaluations (128 sensors calibrated: 3,195 parameters, 0.3-0.4 s a Ceres iteration
// against 0.05 s a gradient) hands over to refine() on the covariance's inverse, which is
// formed anyway, once a step decreased the cost by less than kHandOverCostChange and by at
// most 5 % of the step before (network_ceres.cpp). Not with closed-loop sensors (their
// passes re-solve). When the steps of refine() lowered the cost by more than
// kRecovarianceDecrease (a move of 45 sigma in the information's norm) or moved a sensor
// by more than kRecovarianceMove (geometry: F changes as the move over the ~5 cm between
// sensors, 1e-3 at 50 um), F is inverted again at their end; below both the inverse at
// the hand-over is the one at the optimum to better than 1e-3 in every std (128 sensors,
// handed over 12.6 sigma short: 4e-4).
constexpr double kHandOverCostChange = 1e6;
constexpr double kRecovarianceDecrease = 1e3;
constexpr double kRecovarianceMove = 50e-6;      // m
constexpr double kRecovarianceRotation = 1e-3;   // rad

bool moved_beyond(const NetworkState& a, const NetworkState& b) {
  for (size_t i = 0; i < a.pose.size() && i < b.pose.size(); ++i) {
    const Vec6d d = pose_minus(a.pose[i], b.pose[i]);
    if (d.head<3>().norm() > kRecovarianceMove || d.tail<3>().norm() > kRecovarianceRotation) return true;
  }
  return false;
}

bool hands_over(const NetworkProblem& problem, const JointOptions& opt) {
  if (opt.hand_over_dimension < 0 || any_closed_loop(problem.layout())) return false;
  return problem.index().dimension() >= opt.hand_over_dimension;
}

// Finishes a solve that Ceres handed over: Gauss-Newton steps on the covariance's
// inverse (refine) until the next one is negligible. When the steps went far enough that
// the inverse no longer fits (a step raised the cost after others lowered it), F is
// inverted again where they led and the steps go on once (the covariance is needed there
// anyway). When they cannot finish (the inverse dropped a degenerate sensor, no step
// lowered the cost, or more steps would be needed), Ceres finishes from where they led
// and F is inverted again at its solution.
void finish_handed_over(const NetworkProblem& problem, const SolveOptions& so, const Gauge& gauge,
                        const JointOptions& opt, MeasurementGraph* graph, NetworkState* x, SolveReport* rep,
                        std::optional<NetworkCovariance>* cov, int* passes) {
  constexpr int kMaxRefineSteps = 3;
  NetworkState inverted_at = *x;  // where *cov's inverse was formed
  int steps = 0;
  const auto refine = [&] {
    RefineReport r;
    if ((*cov)->inverted_whole())
      r = problem.refine(x, [&](const Eigen::VectorXd& g) { return (*cov)->solve(g); }, kMaxRefineSteps, so.num_threads);
    steps += r.steps;
    if (r.steps > 0) rep->final_cost = r.cost_after;
    return r;
  };
  RefineReport rr = refine();
  if (!rr.converged && rr.steps > 0) {
    {
      StageTimer t("joint: covariance");
      cov->emplace(problem.layout(), *graph, problem.options(), *x, gauge);
    }
    inverted_at = *x;
    rr = refine();
  }
  rep->iterations += steps;
  if (rr.converged) {
    rep->termination = "CONVERGENCE: the next Gauss-Newton step would change the cost by less than 1e-4 (negligible in chi2; " +
                       std::to_string(steps) + " step(s) on the covariance's inverse after Ceres)";
    if (rr.cost_before - rr.cost_after > kRecovarianceDecrease || moved_beyond(inverted_at, *x)) {
      StageTimer t("joint: covariance");
      cov->emplace(problem.layout(), *graph, problem.options(), *x, gauge);
    }
    return;
  }
  SolveOptions strict = so;
  strict.hand_over_cost_change = 0;
  int more = 0;
  const SolveReport again = solve_with_feedback(problem.layout(), graph, problem.options(), strict,
                                                opt.max_closed_loop_passes, x, &more);
  *passes = std::max(*passes, more);
  *rep = SolveReport{again.termination, again.usable, rep->initial_cost, again.final_cost, rep->iterations + again.iterations, false};
  StageTimer t("joint: covariance");
  cov->emplace(problem.layout(), *graph, problem.options(), *x, gauge);
}

}  // namespace

JointResult solve_joint(const Layout& L, const MeasurementGraph& graph_in, const JointOptions& opt) {
  const auto t0 = std::chrono::steady_clock::now();
  opt.validate();
  check_priors(L, opt);
  MeasurementGraph graph = graph_in;  // the offsets hold the closed-loop terms
  const Gauge gauge = choose_gauge(L, graph, opt.reference);
  const ProblemOptions po = problem_options(opt, gauge, reachable_sensors(L, graph, gauge));

  JointResult out;
  out.calibration = opt.calibration;
  out.state = initial_state(L, opt, gauge, static_cast<int>(graph.frequencies().size()));
  SolveOptions so;
  so.max_iterations = opt.max_iterations;
  so.num_threads = opt.num_threads;
  so.progress = opt.progress;
  const NetworkProblem problem(L, graph, po);  // its graph's closed-loop offsets change in the solve, its index not
  so.hand_over_cost_change = hands_over(problem, opt) ? kHandOverCostChange : 0.0;
  int passes = 0;
  SolveReport rep = [&] {
    StageTimer t("joint: ceres solves");
    return solve_with_feedback(L, &graph, po, so, opt.max_closed_loop_passes, &out.state, &passes);
  }();

  std::optional<NetworkCovariance> cov;
  { StageTimer t("joint: covariance"); cov.emplace(L, graph, po, out.state, gauge); }
  if (rep.handed_over) finish_handed_over(problem, so, gauge, opt, &graph, &out.state, &rep, &cov, &passes);
  out.summary = summarize(problem, out.state, rep, gauge);
  out.summary.closed_loop_passes = passes;
  effective_dof(problem, *cov, &out.summary);
  { StageTimer t("joint: model error"); account_for_model_error(L, graph, po, out.state, &*cov, &out.summary); }
  out.sensors = estimates_of(L, out.state, *cov, opt.calibration);
  out.head_coils = head_estimates_of(L, out.state, *cov);
  if (out.summary.unit_weights) {
    for (auto& e : out.sensors) e.covariance *= out.summary.chi2_per_dof;
    for (auto& h : out.head_coils) h.position_covariance *= out.summary.chi2_per_dof;
  }
  out.summary.rms_position = rms_position_std(out.sensors);
  if (opt.calibration != CalibrationLevel::kNone)
    { StageTimer t("joint: known-calibration bound"); out.summary.rms_position_known_calibration = known_calibration_bound(L, graph, po, out.state, gauge); }
  SE3 T;
  if (gauge.kind == GaugeKind::kFitToNominal)
    T = fit_to_layout(out.sensors, L, opt.nominal_place.empty() ? nullptr : &opt.nominal_place);
  transform_result(T, &out);  // out.to_output was the identity
  out.summary.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return out;
}

}  // namespace opmloc
