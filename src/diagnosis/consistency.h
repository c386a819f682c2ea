// opmloc/diagnosis/consistency.h — sensors whose data disagree with themselves (moved),
// and single couplings no model explains (outlier), after the network is estimated.
//
// Moved: a sensor that slipped sits at one pose for part of the acquisition and at
// another for the rest. With every other sensor held at the estimate, its pose is fitted
// to all its edges and to the two sides of a split, and the likelihood ratio
// D = chi2_all - chi2_one - chi2_two is chi^2(6) for a sensor that stayed put. Splits
// tried: its emissions against its receptions (threshold: the chi^2(6) quantile at
// 1 - false_alarm), and every change point of the acquisition order (the couplings'
// order, the schedule's; Bonferroni over the change points). The best is screened to
// first order (one linearization) and, near its threshold, the emission split and the
// best change point are refitted exactly (a millimetre move is not linear) and the
// better kept; a significant split is refitted once more without the coupling that
// contributes most to it and keeps the smaller statistic (one bad coupling is an
// outlier, not a move). It is
// declared moved when D / inflation exceeds the threshold and the two poses differ by
// min_move_distance (a model error of real hardware also splits them, by less). A model error of the whole array
// splits every sensor: when more than systematic_fraction of them pass, or the largest
// is not relative_factor x the median, none is blamed.
//
// Outlier: an edge whose whitened residual norm^2 exceeds the chi^2(residuals)
// quantile at 1 - false_alarm / (edges per sensor): no pose of its two ends explains it
// (none, when more than systematic_fraction of the edges do: a model error).
#pragma once

#include <string>
#include <vector>

#include "diagnosis/options.h"
#include "estimation/measurement_graph.h"
#include "estimation/network_state.h"
#include "io/layout.h"
#include "io/poses.h"

namespace opmloc {

struct SplitTest {
  double statistic = 0;  ///< D (inflation removed)
  double threshold = 0;
  double separation = 0;  ///< m, between the emission and reception poses
  Pose all, emit, receive;  ///< emit / receive: the two sides of the split
  int emissions = 0, receptions = 0;
  std::vector<int> first, second;  ///< the sides' measurements (indices in the couplings), when refitted
  int largest = -1;  ///< the measurement contributing most to a significant split
  double misfit = 0;  ///< chi2 left at the two poses (inflation removed), when refitted
  int dof = 0;        ///< its degrees of freedom (residuals less 12)
  std::string what;         ///< the split, in words
};

/// The split test of sensor s (its edges in `graph`), the others held at x; `inflation`
/// >= 1 divides the statistic (model error of the whole fit).
SplitTest split_test(const Layout& layout, const MeasurementGraph& graph, const NetworkState& x, SensorIndex s,
                     double inflation, const DiagnosisOptions& options);

/// The split tests of every sensor but those with `skip[s]` (left default), on both cores.
std::vector<SplitTest> split_tests(const Layout& layout, const MeasurementGraph& graph, const NetworkState& x,
                                   double inflation, const std::vector<bool>& skip, const DiagnosisOptions& options);

/// Significant: beyond its threshold, the two poses min_move_distance apart, and what
/// they leave unexplained within max_unexplained x the statistic.
bool split_passes(const SplitTest& test, const DiagnosisOptions& options);

/// Whether `statistic` stands out against the others' split tests: beyond relative_factor
/// x the sensors' median (returned in `typical`) and, when any of the others is
/// significant too, x the k-th largest of them (k = max(3, systematic_fraction x n)).
bool stands_out(double statistic, const std::vector<const SplitTest*>& others, const DiagnosisOptions& options,
                double* typical);

/// The sensor with the largest significant split (-1: none, or not relative_factor x the
/// sensors' median), and whether it stands out against the others as they are. When it
/// does not, the others may split only because it pulls the network (a move the joint
/// solve, and a calibration, spread over its neighbours): network/faults.cpp then leaves
/// its couplings out and asks again.
struct MovedCandidate {
  int sensor = -1;
  bool stands_out = false;
  SplitTest test;
  double typical = 0;  ///< the sensors' median statistic
};
MovedCandidate moved_candidate(const Layout& layout, const MeasurementGraph& graph, const NetworkState& x,
                               double inflation, const std::vector<bool>& skip, const DiagnosisOptions& options);

/// The `moved` diagnostic of a candidate (sensors[0]), with its evidence.
Diagnostic moved_diagnostic(const Layout& layout, const MovedCandidate& candidate, const DiagnosisOptions& options);

/// The candidate, when it stands out, as a `moved` diagnostic; false: none. `skip[s]`: not tested.
bool find_moved(const Layout& layout, const MeasurementGraph& graph, const NetworkState& x, double inflation,
                const std::vector<bool>& skip, const DiagnosisOptions& options, Diagnostic* found, SplitTest* test);

/// The `outlier` diagnostic of one coupling (its measurement index) at x.
Diagnostic outlier_diagnostic(const Layout& layout, const MeasurementGraph& graph, const NetworkState& x,
                              int measurement, double inflation, const DiagnosisOptions& options);

/// Edges beyond their outlier threshold (indices into graph.edges()), with diagnostics.
std::vector<int> find_outliers(const Layout& layout, const MeasurementGraph& graph, const NetworkState& x,
                               double inflation, const DiagnosisOptions& options, std::vector<Diagnostic>* found);

}  // namespace opmloc
