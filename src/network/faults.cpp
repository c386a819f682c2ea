#include "network/faults.h"

#include <algorithm>
#include <cmath>

#include "diagnosis/absorbed_polarity.h"
#include "diagnosis/assignment.h"
#include "diagnosis/consistency.h"
#include "diagnosis/dead_channels.h"
#include "diagnosis/polarity.h"
#include "diagnosis/reduce.h"
#include "estimation/edge_model.h"
#include "estimation/gauge.h"
#include "io/parallel.h"
#include "math/statistics.h"
#include "math/stage_timer.h"

namespace opmloc {

ChannelRepair repair_channels(const Layout& L, const MeasurementGraph& G, const DiagnosisOptions& o) {
  ChannelRepair r;
  DeadChannels dead = [&] { StageTimer t("repair: dead channels"); return find_dead_channels(L, G, o); }();
  r.mask = std::move(dead.mask);
  r.diagnostics = dead.found;
  ReversedChannels rev = [&] { StageTimer t("repair: reversed channels"); return find_reversed_channels(L, G, r.mask, o); }();
  for (auto& d : r.diagnostics) d.repaired = true;  // left out
  for (auto& d : rev.found) d.repaired = true;      // negated back
  MeasurementGraph rewired = G;
  undo_reversals(rev.found, L, &rewired);
  r.diagnostics.insert(r.diagnostics.end(), rev.found.begin(), rev.found.end());
  Swaps sw = [&] { StageTimer t("repair: swaps"); return find_swaps_from_distances(L, rewired, r.mask, o); }();
  for (auto& d : sw.found) d.repaired = true;
  r.place = std::move(sw.place);
  r.start = with_places(L, r.place);
  r.diagnostics.insert(r.diagnostics.end(), sw.found.begin(), sw.found.end());
  r.graph = [&] { StageTimer t("repair: masked graph"); return rewired.masked(r.mask); }();
  return r;
}

PatentResult patent_start(const ChannelRepair& r, const PatentOptions& po) {
  const bool masked = std::any_of(r.mask.dead_axis.begin(), r.mask.dead_axis.end(),
                                  [](const auto& v) { return std::find(v.begin(), v.end(), true) != v.end(); }) ||
                      std::any_of(r.mask.dead_coil.begin(), r.mask.dead_coil.end(),
                                  [](const auto& v) { return std::find(v.begin(), v.end(), true) != v.end(); });
  if (!masked) return localize_patent(r.start, r.graph, po);
  const Layout reduced = reduced_layout(r.start, r.mask);
  return localize_patent(reduced, reduced_graph(r.start, r.graph, r.mask), po);
}

namespace {

// Robust scale of the whitened residuals: the median over edges of r^2 / its chi^2
// median, at least 1 (a few faulty edges do not move it; a model error of the whole
// array does).
double robust_inflation(const Layout& L, const MeasurementGraph& G, const NetworkState& x) {
  StageTimer t("faults: robust_inflation");
  const std::vector<Edge>& edges = G.edges();
  std::vector<double> median;  // chi2 medians per residual count, before the threads (lgamma)
  for (const Edge& e : edges)
    if (e.residuals() >= static_cast<int>(median.size())) median.resize(e.residuals() + 1, 0.0);
  for (size_t k = 1; k < median.size(); ++k) median[k] = chi2_quantile(0.5, static_cast<int>(k));
  std::vector<double> all(edges.size(), -1.0);  // per edge (-1: no residual); both cores
  parallel_for(edges.size(), 0, [&](size_t k) {
    if (edges[k].residuals() == 0) return;
    thread_local EdgeLinearization lin;
    linearize_edge(L, x, edges[k], FieldModel::kExact, EdgeJacobians::kNone, &lin);
    all[k] = lin.residual.squaredNorm() / median[edges[k].residuals()];
  });
  std::vector<double> v;
  for (double a : all)
    if (a >= 0) v.push_back(a);
  if (v.empty()) return 1.0;
  std::nth_element(v.begin(), v.begin() + v.size() / 2, v.end());
  return std::max(1.0, v[v.size() / 2]);
}

struct Work {
  const Layout& L;
  const ChannelRepair& repair;
  const MeasurementGraph& graph;  // of repair (start layout, reversals undone, dead entries masked)
  std::vector<bool> keep;   // per measurement
  std::vector<int> moved;   // sensors
  std::vector<PoseEstimate> moved_estimate;  // at its pose before exclusion
  std::vector<bool> side_kept;  // else the final solve does not place it
};

JointResult solve(Work& w, const std::vector<bool>& keep, JointOptions& jo, const JointResult* previous) {
  StageTimer t("faults: solve (graph+joint)");
  const MeasurementGraph G = w.graph.subset(keep);
  if (previous) {
    jo.initial = previous->state.pose;
    jo.initial_valid.assign(w.L.num_sensors(), true);
    jo.initial_head = previous->state.head;
  }
  return solve_joint(w.L, G, jo);
}

JointResult solve(Work& w, JointOptions& jo, const JointResult* previous) { return solve(w, w.keep, jo, previous); }

// w.keep without sensor s's couplings (emitted and received).
std::vector<bool> keep_without(const Work& w, int s) {
  std::vector<bool> keep = w.keep;
  for (const Edge& e : w.graph.edges())
    if (e.measurement >= 0 && (e.receiver.value == s || (e.source.is_sensor() && e.source.index == s)))
      keep[e.measurement] = false;
  return keep;
}

// A candidate that does not stand out against the others as they are: the joint solve
// (and a calibration) spreads a moved sensor's misfit over its neighbours, which then
// split too. Asked again with its couplings left out (`trial`, solved without them): it
// is the moved one when it stands out against what the others show then.
bool explains_the_others(const Work& w, const std::vector<bool>& keep, const JointResult& trial,
                         std::vector<bool> skip, MovedCandidate* c, const DiagnosisOptions& o) {
  StageTimer st("faults: moved, others without the candidate");
  const MeasurementGraph G = w.graph.subset(keep);
  skip[c->sensor] = true;
  const std::vector<SplitTest> tests = split_tests(w.L, G, trial.state, robust_inflation(w.L, G, trial.state), skip, o);
  std::vector<const SplitTest*> others;
  for (int s = 0; s < w.L.num_sensors(); ++s)
    if (!skip[s]) others.push_back(&tests[s]);
  double typical = 0;
  if (!stands_out(c->test.statistic, others, o, &typical)) return false;
  c->typical = typical;
  return true;
}

// A moved sensor keeps the larger side of its split (the couplings of one pose: the
// neighbours keep most of what it measured and emitted) when that side is consistent
// with one pose by the same test; else (an impure split) all its couplings stay out.
bool keep_larger_side(Work& w, JointOptions& jo, const MovedCandidate& c, const DiagnosisOptions& o,
                      std::vector<bool>* keep, JointResult* j) {
  const std::vector<int>& side = c.test.first.size() >= c.test.second.size() ? c.test.first : c.test.second;
  if (side.size() < 2) return false;
  std::vector<bool> with = *keep;
  for (int m : side) with[m] = true;
  JointResult trial = solve(w, with, jo, j);
  const MeasurementGraph G = w.graph.subset(with);
  const SplitTest t = split_test(w.L, G, trial.state, SensorIndex(c.sensor), robust_inflation(w.L, G, trial.state), o);
  if (split_passes(t, o)) return false;
  *keep = std::move(with);
  *j = std::move(trial);
  return true;
}

// A split one coupling makes (a glitch, pulling the joint solve and with it the
// neighbours' poses) is not a move: solved again without the coupling that contributes
// most to it, no sensor splits any more, even with all its remaining couplings (a move
// seen by two is a move; a calibrated solve may hand the second to its other end). The
// coupling is then an outlier, left out (with a robust loss, kept: step 5 names it).
bool one_coupling(Work& w, JointOptions& jo, const MovedCandidate& c, const DiagnosisOptions& o, JointResult* j,
                  std::vector<Diagnostic>* diags) {
  if (c.test.largest < 0) return false;
  std::vector<bool> keep = w.keep;
  keep[c.test.largest] = false;
  JointResult trial = solve(w, keep, jo, j);
  const MeasurementGraph G = w.graph.subset(keep);
  DiagnosisOptions all = o;
  all.robust_split = false;
  std::vector<bool> skip(w.L.num_sensors(), false);
  for (int s : w.moved) skip[s] = true;
  for (const SplitTest& t : split_tests(w.L, G, trial.state, robust_inflation(w.L, G, trial.state), skip, all))
    if (split_passes(t, o)) return false;
  if (jo.loss.robust()) return true;  // the loss is its model
  const MeasurementGraph before = w.graph.subset(w.keep);
  Diagnostic d = outlier_diagnostic(w.L, before, j->state, c.test.largest, robust_inflation(w.L, before, j->state), o);
  d.evidence += "; it alone split " + w.L.sensors()[c.sensor].id + " (" + c.test.what + ")";
  d.repaired = true;
  diags->push_back(d);
  w.keep = std::move(keep);
  *j = std::move(trial);
  return true;
}

// Step 4: one moved sensor at a time.
void remove_moved(Work& w, JointOptions& jo, const DiagnosisOptions& o, JointResult* j,
                  std::vector<Diagnostic>* diags) {
  std::vector<int> cleared;  // candidates one coupling explained (kept under a robust loss)
  for (int round = 0; round < o.max_moved; ++round) {
    const MeasurementGraph G = w.graph.subset(w.keep);
    std::vector<bool> skip(w.L.num_sensors(), false);
    for (int s : w.moved) skip[s] = true;
    for (int s : cleared) skip[s] = true;
    MovedCandidate c = [&] {
      StageTimer st("faults: find_moved");
      return moved_candidate(w.L, G, j->state, robust_inflation(w.L, G, j->state), skip, o);
    }();
    if (c.sensor < 0) return;
    if (one_coupling(w, jo, c, o, j, diags)) {
      if (jo.loss.robust()) cleared.push_back(c.sensor);
      continue;
    }
    std::vector<bool> keep = keep_without(w, c.sensor);
    JointResult trial = solve(w, keep, jo, j);
    if (!c.stands_out && !explains_the_others(w, keep, trial, skip, &c, o)) return;
    Diagnostic d = moved_diagnostic(w.L, c, o);
    if (!c.stands_out) d.evidence += "; it stands out once the others are solved without it";
    const PoseEstimate before = j->sensors[c.sensor];
    const bool side = keep_larger_side(w, jo, c, o, &keep, &trial);
    d.evidence += side ? "; the larger side kept" : "; all its couplings left out";
    d.repaired = true;
    diags->push_back(d);
    w.moved.push_back(c.sensor);
    w.moved_estimate.push_back(before);
    w.side_kept.push_back(side);
    w.keep = keep;
    *j = std::move(trial);
  }
}

// Step 5: outlier couplings, left out once. With a robust loss they are named and kept:
// the loss is their model (Student-t and Cauchy give them a vanishing weight, Huber a
// bounded one); leaving them out and solving again is the Gaussian model's repair.
void remove_outliers(Work& w, JointOptions& jo, const DiagnosisOptions& o, JointResult* j,
                     std::vector<Diagnostic>* diags) {
  for (int round = 0; round < o.max_outlier_rounds; ++round) {
    const MeasurementGraph G = w.graph.subset(w.keep);
    std::vector<Diagnostic> found;
    const double infl = robust_inflation(w.L, G, j->state);
    StageTimer st("faults: find_outliers");
    const std::vector<int> edges = find_outliers(w.L, G, j->state, infl, o, &found);
    if (edges.empty()) return;
    if (jo.loss.robust()) {  // the loss is their model: named, kept, down-weighted
      for (auto& d : found) d.evidence += "; kept, down-weighted by the " + to_string(jo.loss) + " loss";
      diags->insert(diags->end(), found.begin(), found.end());
      return;
    }
    for (int k : edges) w.keep[G.edges()[k].measurement] = false;
    for (auto& d : found) d.repaired = true;
    diags->insert(diags->end(), found.begin(), found.end());
    *j = solve(w, jo, j);
  }
}

// Step 6: swaps; the output frame refitted on the assigned places.
void repair_swaps(const Layout& L, const DiagnosisOptions& o, JointResult* j, std::vector<Diagnostic>* diags) {
  const Swaps sw = find_swaps(L, j->sensors, o);
  if (sw.found.empty()) return;
  const SE3 T = fit_to_layout(j->sensors, L, &sw.place);
  transform_result(T, j);
  for (auto d : sw.found) {
    d.repaired = true;
    diags->push_back(d);
  }
}

}  // namespace

JointResult solve_with_diagnosis(const Layout& L, const ChannelRepair& repair, JointOptions jo,
                                 const DiagnosisOptions& o, std::vector<Diagnostic>* diags) {
  Work w{repair.start, repair, repair.graph, std::vector<bool>(repair.graph.measurement_count(), true), {}, {}, {}};
  JointResult j = [&] { StageTimer t("faults: first solve"); return solve(w, jo, nullptr); }();
  // Reversals the calibration absorbed (a coil turned by 180 degrees against a prior of
  // a few): undone, and everything solved again on the rewired data.
  if (std::vector<Diagnostic> rev = absorbed_reversals(repair.start, j.state, jo.calibration, o); !rev.empty()) {
    ChannelRepair rewired = repair;
    undo_reversals(rev, repair.start, &rewired.graph);
    for (auto& d : rev) d.repaired = true;
    rewired.diagnostics.insert(rewired.diagnostics.end(), rev.begin(), rev.end());
    diags->insert(diags->end(), rev.begin(), rev.end());
    DiagnosisOptions once = o;
    once.absorbed_sigmas = HUGE_VAL;  // decided: never a second time
    return solve_with_diagnosis(L, rewired, jo, once, diags);
  }
  { StageTimer t("faults: remove_moved"); remove_moved(w, jo, o, &j, diags); }
  { StageTimer t("faults: remove_outliers"); remove_outliers(w, jo, o, &j, diags); }
  const bool swapped = std::any_of(diags->begin(), diags->end(), [](const Diagnostic& d) { return d.kind == FaultKind::kSwapped; });
  if (!swapped) repair_swaps(L, o, &j, diags);
  for (size_t k = 0; k < w.moved.size(); ++k) {
    PoseEstimate& e = j.sensors[w.moved[k]];
    if (!w.side_kept[k]) e = w.moved_estimate[k];
    e.status = Status::kMoved;
  }
  for (int s = 0; s < L.num_sensors(); ++s) {  // nothing live left
    const auto& a = repair.mask.dead_axis, &c = repair.mask.dead_coil;
    const bool no_axis = s < static_cast<int>(a.size()) && std::all_of(a[s].begin(), a[s].end(), [](bool b) { return b; });
    const bool no_coil = s < static_cast<int>(c.size()) && std::all_of(c[s].begin(), c[s].end(), [](bool b) { return b; });
    if (no_axis && no_coil) j.sensors[s].status = Status::kDead;
  }
  return j;
}

}  // namespace opmloc
