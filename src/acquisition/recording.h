// opmloc/acquisition/recording.h — a recording on disk (docs/recording.md):
//   DIR/samples.npy     float64 tesla, shape [samples, channels], C order
//   DIR/recording.json  "opmloc.recording/1": sample rate, channels (sensor id, axis),
//                       the emission schedule and the flags of bad samples.
// Read the samples in Python with two lines:
//   import numpy as np, json
//   x = np.load("DIR/samples.npy"); meta = json.load(open("DIR/recording.json"))
#pragma once

#include <optional>
#include <string>
#include <vector>

namespace opmloc {

class Layout;

struct RecChannel {
  std::string sensor;  ///< sensor id
  int axis = 0;        ///< index into the sensor's measure_axes
};

/// One coil's drive inside a span: current(t) = amplitude * code(t) * sin(2 pi f t + phase)
/// for start <= sample < stop (t = sample / sample_rate from the recording start).
struct Drive {
  int coil = 0;
  double frequency = 0;        ///< Hz (carrier)
  double phase = 0;            ///< rad
  double amplitude = 0;        ///< A
  double nominal_current = 0;  ///< A: the coupling is per this current
  long start = 0, stop = 0;    ///< samples
  std::vector<int> code;       ///< amplitude code (+-1), one chip per `chip` samples; empty: 1
  long chip = 0;               ///< samples per code chip
};

/// The time span of one source: its drives, its off slots, the receivers of its zone.
struct Span {
  std::string source;
  long start = 0, stop = 0;
  std::vector<Drive> drives;
  std::vector<std::pair<long, long>> off_slots;  ///< no emission (ambient reference)
  std::vector<std::string> receivers;            ///< zone: the receivers to demodulate
};

/// Samples to exclude: the emitter measuring its own coil ("blind"), beyond the linear
/// range ("nonlinear"), clipped ("saturated"), or a dead channel ("dead"); kOther: a
/// kind another tool wrote (read, ignored by the chain, as before).
/// The patent's emission protocols (recording_simulator.h): one coil per time slot,
/// carriers, or amplitude codes.
enum class Protocol { kTdm, kFdm, kCdm };
const char* to_string(Protocol p);
/// "tdm", "fdm" or "cdm"; InputError naming `key` otherwise.
Protocol protocol_from_string(const std::string& name, const std::string& key = "protocol");

enum class SampleFlagKind { kBlind, kNonlinear, kSaturated, kDead, kOther };
/// "blind", "nonlinear", "saturated", "dead" (the recording's `flags[].kind`).
const char* to_string(SampleFlagKind kind);
SampleFlagKind sample_flag_kind_from_string(const std::string& name);

struct SampleFlag {
  int channel = 0;
  long start = 0, stop = 0;
  SampleFlagKind kind = SampleFlagKind::kOther;
};

struct RecordingInfo {
  double sample_rate = 2000;
  long samples = 0;
  std::string protocol;  ///< tdm | fdm | cdm
  std::string frame = "helmet";
  std::vector<RecChannel> channels;
  std::vector<Span> schedule;
  std::vector<SampleFlag> flags;
  /// Informational: how it was simulated, the JSON text of the sidecar's "simulation"
  /// object as read or written (empty: none). Nothing interprets it but the two
  /// fields below, which the reader and the simulator also set.
  std::string simulation;
  double line_frequency = 0;            ///< Hz, from simulation.line_frequency when given (0: unknown)
  std::optional<double> linear_range;   ///< T, from simulation.linear_range when given
};

/// The largest |sample| a recording may hold (T): beyond 10 mT a reading is not an OPM's
/// (they saturate at nanotesla), the data are corrupt.
inline constexpr double kMaxRecordedField = 1e-2;

/// Checks a recording against a layout before any estimator sees it: every channel a
/// sensor's measure axis (each at most once), every span's source an element with coils,
/// drives non-empty with coils within the source's, receivers sensors. Throws InputError
/// "what: key: reason".
void validate_recording(const RecordingInfo& info, const Layout& layout, const std::string& what);

/// The drive of coil d at (fractional) sample n normalised to its nominal current (the
/// regressor whose coefficient is the coupling); 0 outside [start, stop).
double drive_value(const Drive& d, double n, double fs);
/// Its quadrature: the same drive 90 degrees behind, -cos(2 pi f n / fs + phase).
double drive_quadrature(const Drive& d, double n, double fs);

/// Sample intervals [start, stop) sorted and merged where they overlap or touch.
std::vector<std::pair<long, long>> merged_intervals(std::vector<std::pair<long, long>> intervals);

/// Groups of spans with identical [start, stop): sources that emit together.
std::vector<std::vector<size_t>> simultaneous_spans(const RecordingInfo& info);

/// Writes DIR/recording.json (its JSON form: acquisition/recording_json.h) and DIR/samples.npy (creates DIR).
void write_recording(const std::string& dir, const RecordingInfo& info,
                     const std::vector<double>& samples);
/// Reads both; validates shapes and indices. Throws InputError "file: key: reason".
RecordingInfo read_recording(const std::string& dir, std::vector<double>* samples);

}  // namespace opmloc
