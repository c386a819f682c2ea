// opmloc/estimation/covariance.h — the covariance of a network estimate in its gauge,
// from the information matrix of the NetworkProblem at the estimate (the Cramér–Rao
// bound when evaluated at the truth with the expected noise).
//
// S = F^-1 over the free components (the held sensor, if any, has zero covariance); in
// the fit-to-nominal gauge every block is then projected as gauge.h describes,
// P S P^T with P = I - G A, A = (G^T W G)^-1 G^T W, evaluated block by block as
// S - G_r (A S)_c - (A S)_r^T G_c^T + G_r (A S A^T) G_c^T without forming P.
//
// Degeneracy: F is inverted after scaling to unit diagonal; when its reciprocal condition
// number is below kSingularRcond, the eigenvectors of the near-null space name the
// sensors (or head coils) that carry them (weight > kNullWeight); they are reported
// "underdetermined", dropped, and the inversion is repeated.
//
// With calibration, each receiver's own components (its gains, axis tilts and gain
// curvature) meet no other receiver's in any edge: F restricted to them is block
// diagonal, and S is formed by the Schur complement (math/dense.h,
// partitioned_spd_inverse), without the blocks between two receivers that no accessor
// reads (128 sensors calibrated: 0.5 s instead of 1.2 s).
#pragma once

#include <vector>

#include <Eigen/Core>

#include "estimation/gauge.h"
#include "estimation/network_problem.h"
#include "math/dense.h"

namespace opmloc {

// Prior-determined gauge modes (the network's rotation against the held sensor's tilts,
// each body frame against its own, the common scale) make F's rcond fall with the SNR:
// 8e-12 at 200 fT/sqrt(Hz) on 128 sensors, 8e-14 at 20 fT, all of them determined. A
// null space proper (a sensor nothing fixes) sits at round-off, below 1e-16.
inline constexpr double kSingularRcond = 1e-15;
inline constexpr double kNullWeight = 0.05;

class NetworkCovariance {
 public:
  /// Inverts the information of `problem` at x (dropping degenerate sensors, which get
  /// Status::kUnderdetermined) and prepares the gauge projection.
  /// `partition`: use the receivers' block-diagonal structure when there is one (false:
  /// the dense inverse throughout; the two agree to round-off).
  NetworkCovariance(const Layout& layout, const MeasurementGraph& graph, ProblemOptions options,
                    const NetworkState& x, const Gauge& gauge, bool partition = true);

  const ParameterIndex& index() const { return index_; }
  Status sensor_status(SensorIndex s) const { return sensor_status_[s.value]; }
  Status head_status(HeadCoilIndex h) const { return head_status_[h.value]; }
  bool active(SensorIndex s) const { return sensor_status_[s.value] == Status::kOk; }

  /// 6x6 covariance of a sensor's pose (zero for the held one in kReference).
  Mat6d pose(SensorIndex s) const;
  /// Covariance of a sensor's pose (6) followed by its free calibration components (in
  /// CalibrationLayout order, held ones with zero rows): (6 + size) square.
  Eigen::MatrixXd pose_and_calibration(SensorIndex s) const;
  /// The joint covariance of the positions of these sensors (3 rows each, in order;
  /// zero rows for one not active): the cross blocks too, 3 k square.
  Eigen::MatrixXd positions(const std::vector<SensorIndex>& sensors) const;
  /// Head coil position (3) and axis tilt (2, tangent_basis of its axis at x), moment error (1).
  Eigen::MatrixXd head_coil(HeadCoilIndex h) const;

  /// F^-1 over the free components, before the gauge projection. Only when it was
  /// inverted whole (not partitioned(): calibration none); aborts otherwise.
  const Eigen::MatrixXd& unprojected() const;
  /// Its diagonal (either way).
  Eigen::VectorXd unprojected_diagonal() const;
  bool partitioned() const { return partitioned_; }
  /// F^-1 g for g over the free components (the Gauss-Newton step of
  /// NetworkProblem::refine); before inflate(), and only when every sensor and head coil
  /// of the problem was kept (inverted_whole()): aborts otherwise.
  Eigen::VectorXd solve(const Eigen::VectorXd& g) const;
  /// Whether F was inverted with nothing dropped as degenerate (the problem's own index).
  bool inverted_whole() const { return whole_ && !inflated_; }
  /// Replaces S by k S + extra (a model-error term over the same components; only when
  /// not partitioned()) and re-prepares the projection.
  void inflate(double k, const Eigen::MatrixXd& extra);

 private:
  Eigen::MatrixXd block(const std::vector<int>& rows, const std::vector<int>& cols) const;
  std::vector<int> pose_rows(SensorIndex s) const;
  Eigen::MatrixXd gauge_rows(const std::vector<int>& rows) const;  // G restricted (rows x 6)
  bool invert(const Eigen::MatrixXd& F, std::vector<int>* degenerate_sensors,
              std::vector<int>* degenerate_heads);
  bool invert_partitioned(const Eigen::MatrixXd& F);
  std::vector<std::vector<int>> receiver_groups() const;
  double entry(int i, int j) const;           // S(i, j), 0 <= i, j < D (never between two groups)
  Eigen::MatrixXd rows(int first, int count) const;  // S(first .. first + count - 1, :)
  void prepare_projection();

  const Layout& L_;
  NetworkState x_;
  Gauge gauge_;
  ProblemOptions opt_;
  ParameterIndex index_;
  std::vector<Status> sensor_status_, head_status_;
  bool partition_ = true;
  bool partitioned_ = false;
  Eigen::MatrixXd S_;   // D x D (not partitioned)
  PartitionedInverse part_;  // partitioned: its blocks
  bool whole_ = true, inflated_ = false;
  std::vector<int> group_of_, row_in_;  // per component: its group (-1: kept), its row there
  bool project_ = false;
  Eigen::MatrixXd G_;   // D x 6 (free components)
  Mat6d G_held_ = Mat6d::Zero();
  bool has_held_ = false;
  Eigen::MatrixXd AS_;  // 6 x D
  Mat6d ASA_ = Mat6d::Zero();
};

}  // namespace opmloc
