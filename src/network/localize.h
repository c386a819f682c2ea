// opmloc/network/localize.h — `opmloc localize` as a library call: joint (default) or
// patent method, output as an opmloc.poses/1 document with a method summary.
//
// Joint method, in named steps: resolve the couplings against the layout; initialise
// with the patent method restricted to the nearest receivers; solve the NetworkProblem
// (with calibration when asked); test the fit's consistency (chi^2 against its 99.9 %
// quantile): when it is inconsistent, `summary.model_mismatch()` is true and the reported
// covariances are inflated to cover the model error (see model_error.h); the summary
// names the worst sensors. Estimates far from any plausible place are flagged.
#pragma once

#include <functional>
#include <string>
#include <vector>

#include "estimation/joint_solver.h"
#include "io/coupling_set.h"
#include "io/layout.h"
#include "io/poses.h"
#include "diagnosis/options.h"
#include "network/patent_method.h"

namespace opmloc {

/// A sensor whose estimate lies farther than this from its nominal place (after the
/// rigid fit) is reported "implausible": the helmet flexes by millimetres, not this.
inline constexpr double kImplausibleDistance = 0.05;  // m

/// The estimate: one maximum-likelihood solve of all poses (joint), or the patent's
/// pairwise estimates averaged and chained (patent).
enum class LocalizeMethod { kJoint, kPatent };
const char* to_string(LocalizeMethod m);
/// "joint" or "patent"; anything else an InputError "what: ...".
LocalizeMethod localize_method(const std::string& s, const std::string& what);

struct LocalizeOptions {
  LocalizeMethod method = LocalizeMethod::kJoint;
  std::string reference;         ///< sensor id anchoring the frame (empty: default gauge)
  FieldModel model = FieldModel::kExact;
  Loss loss;                     ///< robust loss of every coupling (loss.h; default Gaussian)
  int max_iterations = 100;
  CalibrationLevel calibration = CalibrationLevel::kNone;
  /// Scale references (--scale-reference): "ID" (a trusted sensor, its calibration exact)
  /// or "ID1,ID2=DIST" (a known distance in m between two sensors).
  std::vector<std::string> scale_references;
  PatentOptions patent;          ///< zone settings of --method patent
  bool repair = true;            ///< repair the faults found (false: report only; network/faults.h)
  DiagnosisOptions diagnosis;    ///< thresholds of the fault tests
  /// The joint method is initialised by the patent method restricted to the nearest
  /// receivers (they carry most of the information and make the start cheap).
  double init_zone_radius = 0.08;
  std::function<void(const std::string& stage, double fraction)> progress;
  /// Throws InputError naming the option field for a bad value.
  void validate() const;
};

/// Throws InputError for bad configuration (unknown method or reference). With
/// calibration, `calibrated` (optional) receives the calibrated layout: the estimated
/// models and gains, tolerances shrunk to the posterior standard deviations.
PosesFile localize(const Layout& layout, const CouplingSet& couplings,
                   const LocalizeOptions& options = {}, Layout* calibrated = nullptr);

/// What a calibration at `level` cannot estimate with this layout's tolerances (sensors
/// without tolerances, zero gain/moment or tilt tolerances): one sentence each; written
/// into the poses summary's "warnings" by localize().
std::vector<std::string> calibration_notes(const Layout& layout, CalibrationLevel level);

/// Resolves --scale-reference items: "ID" (a trusted sensor) or "ID1,ID2=DIST" (m).
void apply_scale_references(const Layout& layout, const std::vector<std::string>& refs,
                            std::vector<SensorIndex>* trusted, std::vector<DistancePrior>* distances);

}  // namespace opmloc
