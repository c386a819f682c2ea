// opmloc/tracking/tracker.h — `opmloc track`: streaming localization of moving sensors.
//
// The recording is cut into sliding windows (inside each emission span; across the whole
// duration for continuously emitting fixed sources); each window is demodulated
// (acquisition/demodulator.h) into couplings and fused by the EKF (pose_ekf.h), one
// window at a time, in time order. With fixed external sources every sensor is tracked
// by its own filter in the layout frame (case a); otherwise one joint filter tracks the
// whole self-localizing network (case b) and its output is rigidly fitted to the initial
// layout (the network's global motion is not observable). Head coils are tracked apart
// (tracking/head_tracker.h), with the sensors where the filters hold them.
#pragma once

#include <functional>
#include <string>
#include <vector>

#include "acquisition/demodulator.h"
#include "acquisition/recording.h"
#include "io/head_pos_io.h"
#include "io/layout.h"
#include "physics/se3.h"
#include "tracking/pose_ekf.h"

namespace opmloc {

/// The evolution model: constant velocity, the patent's identity (random walk), or auto
/// (constant velocity with fixed sources, identity for a self-localizing network).
enum class Evolution { kAuto, kConstantVelocity, kIdentity };
/// "auto", "cv" or "identity"; anything else an InputError "what: ...".
Evolution evolution_from_string(const std::string& s, const std::string& what);
/// The filters' start: the nominal layout, a joint solve of the first round, or auto.
enum class TrackInit { kAuto, kNominal, kBatch };
/// "auto", "nominal" or "batch"; anything else an InputError "what: ...".
TrackInit track_init_from_string(const std::string& s, const std::string& what);

struct TrackerOptions {
  double window = 0.2;  ///< s
  double hop = 0.1;     ///< s
  /// cv, identity or auto: constant velocity with fixed sources (head motion), the patent's
  /// identity evolution for a self-localizing network (slowly moving sensors, velocity
  /// not observable window by window). With auto, the process noise defaults to the
  /// mode's (ekf.q_* are used when `custom_noise`).
  Evolution evolution = Evolution::kAuto;
  bool custom_noise = false;
  EkfOptions ekf;
  DemodOptions demod = [] {
    DemodOptions d;
    d.poly_degree = 2;  // short windows: offset, drift and its slope
    return d;
  }();
  bool smooth = false;  ///< Rauch–Tung–Striebel smoother over the whole recording
  /// With fixed sources and constant velocity (and no smoother): each sensor followed by
  /// a moving, a steady and a still model, mixed by their probabilities
  /// (tracking/motion_models.h): a helmet at rest is tracked with the precision of a
  /// static fit, and a slow drift is followed with an honest std.
  bool multiple_model = true;
  /// nominal, batch or auto: nominal with fixed sources (the iterated EKF converges from
  /// it in one window), batch (joint solve of the first round) for a self-localizing network
  /// or with head coils (their constellation then starts converged with the sensors)
  TrackInit init = TrackInit::kAuto;
  std::function<void(double)> progress;
  /// Throws InputError "field: expected ..." for a value outside its meaning.
  void validate() const;
};

/// Custom process noise (TrackerOptions::custom_noise), both values given: m^2/s^3 and
/// rad^2/s^3 (cv) or m^2/s and rad^2/s (identity), each in [0, 1000]; else an InputError
/// "what: give both, in [0, 1000]" (`what` names them as the caller does: flags, arguments).
void set_process_noise(TrackerOptions* t, double q_position, double q_rotation, const std::string& what);

/// Reporting limit of `opmloc track`: a window whose position std exceeds it says
/// "uncertain" instead of "ok" (m).
inline constexpr double kTrackUncertainStd = 5e-3;

struct TrackRowOut {
  double time = 0;
  SensorIndex sensor;
  Pose pose;
  Mat6d covariance = Mat6d::Zero();
  Status status = Status::kOk;
  double nis = 0;  ///< sum over this window's measurements of the sensor
  int nis_dof = 0;
  int accepted = 0, rejected = 0;
};

struct TrackResult {
  std::vector<TrackRowOut> rows;  ///< one per sensor per window, time order
  std::vector<UpdateLog> updates;
  int windows = 0;
  double seconds = 0;
  double demod_seconds = 0;  ///< of which demodulating the windows
  double duration = 0;  ///< s of recording
  std::string mode;     ///< "independent" (fixed sources) or "joint"
  /// With nasion, LPA and RPA head coils: the head per window, in the frame of the sensor
  /// poses (the layout frame; docs/head_coils.md)
  /// (tracking/head_tracker.h), for io/head_pos_io.h's write_head_pos.
  std::vector<HeadPositionRow> head;
};

TrackResult track_recording(const Layout& layout, const RecordingInfo& info,
                            const std::vector<double>& samples, const TrackerOptions& options);

/// A joint network without an external reference, reported in the frame of the layout:
/// each window's constellation (rows k .. k+N-1 in sensor order) rigidly fitted onto the
/// layout's nominal positions, T = argmin sum |T p_i - p_layout_i|^2; every pose moves by
/// T and its covariance with it (Ad_T Sigma Ad_T^T, physics/se3.h), so that pose and
/// covariance stay in one frame. Returns each window's T (layout <- estimate).
std::vector<SE3> fit_windows_to_layout(const Layout& layout, TrackResult* result);

/// TSV: time id px py pz exx exy exz eyx eyy eyz ezx ezy ezz status pos_std ori_std nis
/// nis_dof accepted rejected (exx exy exz: the sensor's x axis in the layout frame).
void write_track(const std::string& path, const Layout& layout, const TrackResult& result);

}  // namespace opmloc
