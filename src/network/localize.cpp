#include "network/localize.h"

#include <algorithm>
#include <chrono>
#include <limits>
#include <map>
#include <set>
#include <sstream>

#include "estimation/head_coils.h"
#include "network/faults.h"
#include "io/file_util.h"
#include "io/option_checks.h"
#include "math/statistics.h"
#include "math/stage_timer.h"

namespace opmloc {

void apply_scale_references(const Layout& L, const std::vector<std::string>& refs, std::vector<SensorIndex>* trusted,
                            std::vector<DistancePrior>* distances) {
  for (const std::string& r : refs) {
    const auto eq = r.find('=');
    if (eq == std::string::npos) {
      trusted->push_back(L.sensor_index(r, "scale_reference"));
      continue;
    }
    const std::string ids = r.substr(0, eq), dist = r.substr(eq + 1);
    const auto comma = ids.find(',');
    if (comma == std::string::npos) throw InputError("scale_reference: expected ID or ID1,ID2=DIST, got \"" + r + "\"");
    DistancePrior d;
    d.a = L.sensor_index(ids.substr(0, comma), "scale_reference");
    d.b = L.sensor_index(ids.substr(comma + 1), "scale_reference");
    try {
      size_t used = 0;
      d.distance = std::stod(dist, &used);
      if (used != dist.size()) throw std::invalid_argument(dist);
    } catch (const std::exception&) {
      throw InputError("scale_reference: \"" + dist + "\" is not a distance in metres");
    }
    if (!(d.distance > 0) || d.distance > 1.0 || d.a == d.b)
      throw InputError("scale_reference: the distance must be in (0, 1] m between two different sensors");
    d.sigma = 1e-6;  // a known distance: 1 um
    distances->push_back(d);
  }
}

namespace {

JointOptions joint_options(const Layout& L, const LocalizeOptions& opt, const PatentResult& init) {
  JointOptions jo;
  if (!opt.reference.empty()) jo.reference = L.sensor_index(opt.reference, "reference");
  jo.model = opt.model;
  jo.loss = opt.loss;
  jo.max_iterations = opt.max_iterations;
  jo.calibration = opt.calibration;
  apply_scale_references(L, opt.scale_references, &jo.trusted, &jo.distances);
  for (const auto& e : init.sensors) {
    jo.initial.push_back(e.pose);
    jo.initial_valid.push_back(e.ok());
  }
  if (opt.progress) {
    jo.progress = [&](int it, double) { opt.progress("joint", std::min(1.0, it / 20.0)); };
  }
  return jo;
}

// A sensor estimated far from every nominal place (after the fit) is not believable (a
// swapped sensor sits at another's place).
void flag_implausible(const Layout& L, std::vector<PoseEstimate>* est) {
  for (size_t i = 0; i < est->size(); ++i) {
    PoseEstimate& e = (*est)[i];
    if (!e.ok()) continue;
    double d = std::numeric_limits<double>::infinity();
    for (const auto& s : L.sensors()) d = std::min(d, (e.pose.position - s.pose.position).norm());
    if (!std::isfinite(d) || !e.covariance.allFinite()) {
      e.status = Status::kNonFinite;
    } else if (d > kImplausibleDistance) {
      e.status = Status::kImplausible;
    }
  }
}

// A sensor the couplings say (almost) nothing about is not ok: a position std beyond
// what the nominal layout already tells (kImplausibleDistance: every sensor lies that
// near a nominal place, or it is implausible), an orientation std beyond
// kUninformedAngle, or an exactly zero or non-finite std (a singular problem the solver did not
// see, e.g. every nominal sensor at one point). The gauge's reference (`exact`: taken
// as exact by definition, zero covariance) is exempt from the zero test only.
void flag_uninformed(std::vector<PoseEstimate>* est, const std::string& exact) {
  constexpr double kUninformedAngle = 0.5;  // rad (~29 degrees): a tilt prior is a few degrees
  for (PoseEstimate& e : *est) {
    if (!e.ok()) continue;
    const Eigen::Vector3d vp = e.covariance.diagonal().head<3>(), vo = e.covariance.diagonal().tail<3>();
    if (!e.covariance.allFinite()) {
      e.status = Status::kNonFinite;
    } else if ((e.id != exact && (!(vp.minCoeff() > 0) || !(vo.minCoeff() > 0))) ||
               std::sqrt(vp.maxCoeff()) > kImplausibleDistance || std::sqrt(vo.maxCoeff()) > kUninformedAngle) {
      e.status = Status::kUnderdetermined;
    }
  }
  // The reference alone is no localization (its pose is the layout's, by definition).
  if (std::count_if(est->begin(), est->end(), [](const PoseEstimate& e) { return e.ok(); }) == 1)
    for (PoseEstimate& e : *est)
      if (e.ok() && e.id == exact) e.status = Status::kUnderdetermined;
}

// Evidence counted once: a measurement given several times with the same values (a copy,
// not a new acquisition) is kept once; repeats with different values are independent
// acquisitions and stay. Either way one diagnostic says so.
// "A, B and C" or "A, B, C and 7 more sources".
std::string short_list(const std::set<std::string>& ids) {
  std::string out;
  size_t k = 0;
  for (const std::string& id : ids) {
    if (k == 4 && ids.size() > 5) return out + " and " + std::to_string(ids.size() - 4) + " more sources";
    out += (k == 0 ? "" : k + 1 == ids.size() ? " and " : ", ") + id;
    ++k;
  }
  return (ids.size() == 1 ? "source " : "sources ") + out;
}

void count_evidence_once(CouplingSet* set, std::vector<Diagnostic>* diagnostics) {
  std::map<std::pair<std::string, std::string>, std::vector<size_t>> seen;
  std::vector<Measurement> kept;
  std::set<std::string> copied_rx, repeated_rx, repeated_src;
  int copies = 0, repeats = 0;
  auto equal = [](const Eigen::MatrixXd& a, const Eigen::MatrixXd& b) {
    return a.rows() == b.rows() && a.cols() == b.cols() && (a.size() == 0 || a == b);
  };
  auto same = [&](const Measurement& a, const Measurement& b) {
    return equal(a.coupling, b.coupling) && equal(a.covariance, b.covariance) && equal(a.quadrature, b.quadrature);
  };
  for (Measurement& m : set->measurements) {
    auto& prev = seen[{m.source, m.receiver}];
    bool copy = false;
    for (size_t k : prev) copy = copy || same(kept[k], m);
    if (copy) {
      ++copies;
      copied_rx.insert(m.receiver);
      continue;
    }
    if (!prev.empty()) {
      ++repeats;
      repeated_rx.insert(m.receiver);
      repeated_src.insert(m.source);
    }
    prev.push_back(kept.size());
    kept.push_back(std::move(m));
  }
  set->measurements = std::move(kept);
  if (copies > 0)
    diagnostics->push_back(Diagnostic{FaultKind::kDuplicateMeasurements, {copied_rx.begin(), copied_rx.end()}, -1, -1,
                                      static_cast<double>(copies), 0.0,
                                      std::to_string(copies) + " measurements repeat another of the same source and "
                                      "receiver with the same values: counted once", true, ""});
  if (repeats > 0)
    diagnostics->push_back(Diagnostic{FaultKind::kRepeatedMeasurements, {repeated_rx.begin(), repeated_rx.end()}, -1, -1,
                                      static_cast<double>(repeats), 0.0,
                                      std::to_string(repeats) + " measurements of " + short_list(repeated_src) +
                                          " repeat a source and receiver with other values (e.g. a source emitting "
                                          "in several groups of a plan): combined as independent acquisitions (their "
                                          "std shrinks accordingly)",
                                      false, ""});
}

// The patent estimate is not a least-squares fit: its chi^2 exceeds the fit's by its
// inefficiency. Its covariances are inflated by chi^2 / dof when above 1, and a model
// mismatch is reported only beyond kPatentMismatchFactor times the fit's quantile.
void patent_consistency(const Layout& L, const MeasurementGraph& g, const Loss& loss, PosesFile* out) {
  constexpr double kPatentMismatchFactor = 2.0;
  NetworkState x = NetworkState::nominal(L);
  std::vector<bool> active(L.num_sensors(), false);
  for (int i = 0; i < L.num_sensors(); ++i)
    if (out->sensors[i].ok()) {
      x.pose[i] = out->sensors[i].pose;
      active[i] = true;
    }
  ProblemOptions po;
  po.active = active;
  po.chain_gains = false;
  po.loss = loss;
  const NetworkProblem P(L, g, po);
  int residuals = 0;
  const double chi2 = P.chi2(x, &residuals);
  const int dof = residuals - P.index().dimension();
  const double per_dof = dof > 0 ? chi2 / dof : 0.0;
  const bool testable = !g.unit_weights() && dof > 0;
  const double quantile = testable ? chi2_quantile(kMismatchProbability, dof) / dof : 0.0;
  out->summary.patent_fit = FitConsistency{per_dof, testable && per_dof > kPatentMismatchFactor * quantile,
                                            std::max(1.0, per_dof)};
  if (per_dof > 1)
    for (auto& e : out->sensors) e.covariance *= per_dof;
}

JointOptions joint_start(const Layout& L, const MeasurementGraph& graph, const PatentResult& patent,
                         const LocalizeOptions& opt) {
  JointOptions jo = joint_options(L, opt, patent);
  if (L.num_head_coils() > 0) {
    // Head coils start from a grid search with the sensors where the patent method put them.
    std::vector<Pose> sensors;
    for (int i = 0; i < L.num_sensors(); ++i)
      sensors.push_back(patent.sensors[i].ok() ? patent.sensors[i].pose : L.sensors()[i].pose);
    jo.initial_head = initial_head_coils(L, graph, sensors);
  }
  return jo;
}

// The joint estimate with its faults found (network/faults.h); repaired unless
// opt.repair is off, then the raw data's estimate with the same diagnostics.
JointResult joint_estimate(const Layout& L, const MeasurementGraph& raw, const ChannelRepair& repair,
                           const PatentResult& patent, const LocalizeOptions& opt, std::vector<Diagnostic>* diags) {
  JointResult j =
      solve_with_diagnosis(L, repair, joint_start(repair.start, repair.graph, patent, opt), opt.diagnosis, diags);
  if (opt.repair) return j;
  for (auto& d : *diags) d.repaired = false;
  PatentOptions po = opt.patent;
  po.model = opt.model;
  po.loss = opt.loss;
  po.reference = opt.reference;
  if (po.zone_hops <= 0) po.zone_radius = std::min(po.zone_radius, opt.init_zone_radius);
  const PatentResult p0 = localize_patent(L, raw, po);
  return solve_joint(L, raw, joint_start(L, raw, p0, opt));
}

}  // namespace

std::vector<std::string> calibration_notes(const Layout& L, CalibrationLevel level) {
  std::vector<std::string> out;
  if (level == CalibrationLevel::kNone) return out;
  int no_gain = 0, no_tilt = 0, none = 0;
  for (const auto& e : L.sensors()) {
    const Tolerances& t = e.model.tolerances;
    none += !t.any();
    no_gain += t.any() && !(t.gain > 0 && t.moment > 0);
    no_tilt += t.any() && !(t.axis > 0 && t.coil_axis > 0);
  }
  const int N = L.num_sensors();
  if (none > 0)
    out.push_back(strformat("%d of %d sensors have no tolerances: their model is held exact", none, N));
  if (no_gain > 0)
    out.push_back(strformat("%d of %d sensors have a zero gain or moment tolerance: those are held exact", no_gain, N));
  if (level == CalibrationLevel::kFull && no_tilt > 0)
    out.push_back(strformat("calibrate full: %d of %d sensors have a zero axis_deg or coil_axis_deg tolerance: "
                            "those tilts are held at their nominal (as with calibrate gains)",
                            no_tilt, N));
  return out;
}

const char* to_string(LocalizeMethod m) { return m == LocalizeMethod::kPatent ? "patent" : "joint"; }

LocalizeMethod localize_method(const std::string& s, const std::string& what) {
  if (s == "joint") return LocalizeMethod::kJoint;
  if (s == "patent") return LocalizeMethod::kPatent;
  throw InputError(what + ": unknown method \"" + s + "\" (expected joint or patent)");
}

void LocalizeOptions::validate() const {
  if (method != LocalizeMethod::kJoint && method != LocalizeMethod::kPatent) throw InputError("method: unknown method");
  loss.validate();
  if (max_iterations < 1 || max_iterations > 10000) throw InputError("max_iterations: expected 1 to 10000");
  patent.validate();
  diagnosis.validate();
  check_range(init_zone_radius, 0.0, 10.0, "init_zone_radius", LowBound::kOpen);
  for (const std::string& r : scale_references)
    if (calibration == CalibrationLevel::kNone && r.find('=') == std::string::npos)
      throw InputError("scale_reference: \"" + r + "\" trusts that sensor's gains and moments, which only a "
                       "calibration (calibrate gains or full) estimates; without one every model is the layout's "
                       "(a known distance ID1,ID2=DIST still counts)");
  if (method == LocalizeMethod::kPatent && calibration != CalibrationLevel::kNone)
    throw InputError("calibrate: the patent method is uncalibrated; use the joint method");
}

PosesFile localize(const Layout& layout, const CouplingSet& couplings_in, const LocalizeOptions& opt,
                   Layout* calibrated) {
  opt.validate();
  if (!opt.reference.empty()) layout.sensor_index(opt.reference, "reference");
  if (couplings_in.measurements.empty()) throw InputError("couplings: measurements: no measurements");
  CouplingSet couplings = couplings_in;
  PosesFile out;
  {
    StageTimer t("localize: resolve + evidence");
    resolve(&couplings, layout, "couplings");
    count_evidence_once(&couplings, &out.diagnostics);
  }
  out.frame = layout.frame;
  out.method = to_string(opt.method);
  PatentOptions po = opt.patent;
  po.model = opt.model;
  po.loss = opt.loss;
  po.reference = opt.reference;
  if (opt.method == LocalizeMethod::kJoint && po.zone_hops <= 0) po.zone_radius = std::min(po.zone_radius, opt.init_zone_radius);
  // The patent result is the answer: its covariance propagated through the chain (the
  // joint solver's start needs none).
  if (opt.method == LocalizeMethod::kPatent && po.propagation_draws <= 0) po.propagation_draws = kPatentPropagationDraws;
  if (opt.progress) opt.progress("patent", 0.0);
  const DiagnosisOptions dopt = opt.diagnosis;
  // The one input of everything below: the diagnosis, the patent method, the joint solve,
  // the fault loop (each repair a new graph by the same rules).
  const MeasurementGraph graph = [&] { StageTimer t("localize: graph build"); return MeasurementGraph::build(layout, couplings); }();
  const ChannelRepair repair = [&] { StageTimer t("localize: repair_channels"); return repair_channels(layout, graph, dopt); }();
  const PatentResult patent = [&] { StageTimer t("localize: patent start"); return patent_start(repair, po); }();
  out.diagnostics.insert(out.diagnostics.end(), couplings.diagnostics.begin(), couplings.diagnostics.end());  // what the acquisition saw
  out.diagnostics.insert(out.diagnostics.end(), repair.diagnostics.begin(), repair.diagnostics.end());
  if (opt.method == LocalizeMethod::kPatent) {
    out.sensors = patent.sensors;
    out.summary.method = "patent";
    out.summary.patent = patent.summary;
    out.summary.time_s = patent.summary.seconds;
    patent_consistency(layout, graph, opt.loss, &out);
  } else {
    StageTimer tj("localize: joint_estimate");
    const JointResult j = joint_estimate(layout, graph, repair, patent, opt, &out.diagnostics);
    out.sensors = j.sensors;
    out.head_coils = j.head_coils;
    out.device_to_head = device_to_head(out.head_coils);
    out.summary.method = "joint";
    out.summary.joint = j.summary;
    out.summary.patent = patent.summary;
    out.summary.time_s = j.summary.seconds + patent.summary.seconds;
    out.summary.calibration = to_string(opt.calibration);
    if (opt.calibration != CalibrationLevel::kNone) {
      out.summary.bound_rms_position = j.summary.rms_position;
      out.summary.bound_rms_position_known_calibration = j.summary.rms_position_known_calibration;
      out.summary.weak_modes =
          "a common scale of all gains and moments against all distances is fixed only by the priors "
          "(or by a fixed source with a calibrated moment, or --scale-reference)";
      if (calibrated) *calibrated = calibrated_layout_of(layout, j);
    }
    if (!j.summary.usable)
      for (auto& e : out.sensors)
        if (e.ok()) e.status = Status::kSolverFailed;
  }
  flag_implausible(layout, &out.sensors);
  flag_uninformed(&out.sensors, opt.method == LocalizeMethod::kPatent ? patent.summary.reference : opt.reference);
  const std::vector<std::string> notes = calibration_notes(layout, opt.calibration);
  out.summary.warnings = notes;
  int n_ok = 0;
  for (const auto& e : out.sensors) n_ok += e.ok();
  out.summary.sensors_ok = n_ok;
  out.summary.sensors_total = static_cast<int>(out.sensors.size());
  out.summary.measurements = static_cast<int>(couplings.measurements.size());
  if (opt.progress) opt.progress(to_string(opt.method), 1.0);
  return out;
}

}  // namespace opmloc
