// opmloc/acquisition/recording_simulator.h — time series of a whole acquisition: the
// patent's emission protocols (claims 2–8, 10–11) played on a layout taken as truth.
//
// Per channel: g a.(R^T B) with B the coils' fields (exact model; closed-loop feedback
// included when the layout says closed_loop) driven by the schedule, plus the ambient
// field (residual static offset after the sensor's field nulling, slow drift, 50 Hz and
// harmonics, spatial gradients); the sum is seen through the sensor's response (a
// first-order low-pass per sensor, bilinear with prewarping, and a delay of the chain:
// the signal at t is the field at t - delay), then white noise of density rho and 1/f
// noise with a corner frequency, through a response that is linear up to `linear_range`,
// compresses beyond it (flagged "nonlinear") and clips at `saturation` (flagged
// "saturated"). The emitting sensor is blind while it emits (NaN, flagged).
//
// Protocols (one span of `duration_per_source` per source, sources in `source_order`):
//   tdm: one off slot (ambient reference, claim 4), then one coil per slot (claim 3);
//   fdm: the m coils at once on distinct carriers (claims 5–6);
//   cdm: the m coils at once on one carrier, amplitudes coded by orthogonal Walsh codes
//        of 4 chips (claim 2).
// Carriers: fdm and tdm alternate between two spread sets, {18, 42, 78} and {22, 54, 90}
// Hz, source by source, so that every receiver sees six frequencies across 10–100 Hz:
// what separates a sensor's bandwidth from its delay (docs/acquisition.md). cdm cycles
// one carrier per source through {18, 30, 42, 54, 78, 90} Hz for the same reason.
//
// Faults (`faults`, acquisition/faults.h) are injected at the raw level, so that
// recordings exercise the whole chain.
#pragma once

#include <cstdint>
#include <functional>
#include <optional>
#include <string>
#include <vector>

#include "acquisition/faults.h"
#include "acquisition/recording.h"
#include "acquisition/schedule.h"
#include "io/layout.h"
#include "physics/coupling.h"

namespace opmloc {

struct AmbientModel {
  double static_offset = 0;    ///< T, std of the residual static field per channel
  double drift = 0;            ///< T, peak amplitude of the slow uniform drift
  double drift_gradient = 0;   ///< T/m, peak of the drifting gradient
  double line = 0;             ///< T, amplitude of the line-frequency fundamental
  double line_gradient = 0;    ///< T/m, line-frequency gradient
  double line_frequency = 50;  ///< Hz
};

/// "unshielded" (>= 1 nT drift, >= 100 pT at 50 Hz), "shielded" (a magnetically shielded
/// room: ~100x less), or "none". Throws InputError for another name.
AmbientModel ambient_preset(const std::string& name);


struct RecordingSimOptions {
  Protocol protocol = Protocol::kFdm;
  double sample_rate = 2000;             ///< Hz
  double duration_per_source = 0.5;      ///< s
  double noise_density = 200e-15;        ///< T/sqrt(Hz), white
  double corner_frequency = 2.0;         ///< Hz, 1/f corner (0: white only)
  std::string ambient = "unshielded";
  double linear_range = 4e-9;            ///< T
  double saturation = 6e-9;              ///< T
  double zone_radius = 0.20;             ///< m: receivers demodulated for each source
  std::vector<std::string> source_order; ///< empty: sensors, fixed sources, head coils (layout order)
  /// One carrier per coil for every source (overrides the alternating spread sets).
  std::vector<double> fdm_frequencies;
  double carrier = 0;                    ///< Hz: one carrier for tdm/cdm (0: the spread plan)
  std::uint64_t seed = 1;
  FieldModel model = FieldModel::kExact;
  /// Sensor response: per-sensor low-pass cut-off drawn uniformly in [lo, hi] Hz (both 0:
  /// flat), and a delay of the acquisition chain (s).
  double bandwidth_lo = 0, bandwidth_hi = 0;
  double delay = 0;
  FaultSpec faults;
  /// Optional motion: the true layout at time t (s). Couplings are re-evaluated every
  /// `motion_step` seconds. Null: static layout.
  std::function<Layout(double t)> layout_at;
  double motion_step = 0.01;
  /// > 0: total duration (s). Sequential spans repeat the source order until it is
  /// filled (motion recordings); 0: one span per source.
  double duration = 0;
  /// With fixed sources or head coils: they all emit for the whole `duration`, each coil
  /// on its own carrier (multiples of 5 Hz in 15..95 Hz without 50), the tracking set-up;
  /// sensors' own coils stay off.
  bool continuous_fixed_sources = false;
  /// Carriers kept out of [band_lo, band_hi] Hz (both 0: no band): the band of interest
  /// (the brain's) stays free of drives. The spread sets, the cdm carriers and the
  /// continuous emission's carriers are then drawn from even frequencies outside the band
  /// (2 Hz clear of it, 3 Hz of the line harmonics) up to min(fs / 10, 200) Hz.
  double band_lo = 0, band_hi = 0;
  bool has_band() const { return band_hi > 0; }
  bool in_band(double f) const { return has_band() && f >= band_lo && f <= band_hi; }
  /// An additive brain-like source (`opmloc clean`'s tests): a magnetic dipole at the
  /// sensors' centroid plus `brain_offset` (m, outer frame), moment along `brain_axis`,
  /// oscillating at 6 and 11 Hz; `brain_field` is its field amplitude on its axis at 7 cm
  /// (T; 0: none). It is seen through the sensors' response, like the ambient field.
  double brain_field = 0;
  Vec3d brain_offset = Vec3d::Zero();
  Vec3d brain_axis = Vec3d::UnitX();
  /// false: the same recording with no drive (same noise, ambient and brain samples; the
  /// would-be emitters keep their noise-free field while they would be blind): the
  /// drive-free twin that `clean` is measured against.
  bool render_drives = true;
  /// A drive program to play instead of the protocol (`simulate --schedule`, e.g. from
  /// `opmloc plan`: spans may overlap, many sources at once); time 0 is the first sample
  /// and the recording ends with the last span. The protocol's own options are then unused.
  std::optional<ScheduleFile> program;
  /// Spans too short for their carriers (acquisition/span_check.h) are refused; true:
  /// recorded anyway, as another tool would (the demodulator then refuses them).
  bool allow_short_spans = false;
  std::function<void(double fraction)> progress;
  /// Throws InputError naming the field for a bad value (recording_simulator.cpp lists
  /// the bounds: at most kMaxSimulatedSamples samples, ...).
  void validate() const;
};

/// The most samples x channels a simulation will allocate (an input error beyond it).
inline constexpr double kMaxSimulatedValues = 2.0e9;

struct SimulatedRecording {
  RecordingInfo info;
  std::vector<double> samples;  ///< [samples, channels], T
  double acquisition_time = 0;  ///< s
  /// The sensors' own moves as played (faults.h: each move's time resolved) and the seed
  /// of their directions: apply_faults(layout at t, {moves}, t, move_seed) is where the
  /// moved sensors were (the truth of a track).
  std::vector<FaultSpec::Move> moves;
  std::uint64_t move_seed = 0;
};

/// Throws InputError for bad options (unknown protocol, m > 3 for cdm, ...).
SimulatedRecording simulate_recording(const Layout& truth, const RecordingSimOptions& options);

/// The acquisition's plan only (channels, schedule, sample count; no samples): what
/// `opmloc schedule` writes.
RecordingInfo plan_acquisition(const Layout& layout, const RecordingSimOptions& options);

}  // namespace opmloc
