// opmloc/acquisition/demodulator.h — recording -> couplings (`opmloc demodulate`).
//
// For every span (one source) and every receiver channel of its zone, ordinary least
// squares on the span's samples with the model
//   y(t) = sum_j c_j r_j(t) + sum_k d_k P_k(t) + sum_h (a_h cos + b_h sin)(2 pi h f_line t)
// r_j the known drive of coil j normalised to its nominal current (so c_j is the
// coupling, its sign referenced to the drive's phase), P_k Legendre polynomials over the
// span (static offset and drift; for tdm the off slot is where they are pinned down: the
// off-slot subtraction of claim 4), and line-frequency harmonics (ambient rejection).
// Flagged samples (blind, nonlinear, saturated, dead) are excluded per channel. sigma
// comes from the residuals: s^2 (X^T X)^-1 with s^2 = RSS / (N - p), not assumed.
#pragma once

#include <functional>
#include <map>
#include <string>
#include <vector>

#include "acquisition/recording.h"
#include "io/couplings_io.h"
#include "io/layout.h"

namespace opmloc {

struct DemodOptions {
  int poly_degree = 3;         ///< drift polynomial per span
  int harmonics = 5;           ///< line-frequency harmonics removed
  double line_frequency = 0;   ///< Hz; 0: from the recording (simulation) or 50
  double min_valid_fraction = 0.5;  ///< fewer valid samples in a span: channel dropped
  double settle_ms = 0;        ///< ms left out after every switch (0: from the response)
  bool no_response = false;    ///< skip the response estimation (in-phase only)
  std::function<void(double fraction)> progress;  ///< optional, once per span
};

struct DemodReport {
  int pairs = 0;               ///< written
  int pairs_dropped = 0;       ///< a receiver channel had too few valid samples
  long samples_excluded = 0;   ///< flagged samples left out of the regressions
  double seconds = 0;
  std::string response = "not estimated";  ///< what the response estimation identified
  std::vector<std::string> warnings;
};

/// The drive of coil d at sample n normalised to its nominal current (the regressor
/// whose coefficient is the coupling); 0 outside [start, stop).
double drive_regressor(const Drive& d, long n, double fs);

/// Demodulation of arbitrary intervals of one recording (the tracker's sliding windows).
class Demodulator {
 public:
  /// With a layout, every measurement comes out resolved against it (source_ref,
  /// receiver_ref), the span's ids looked up once here.
  Demodulator(const RecordingInfo& info, const std::vector<double>& samples,
              const DemodOptions& options = {}, const Layout* layout = nullptr);
  /// Couplings of the spans `targets` (indices into info.schedule, all emitting over
  /// [a, b)) from the samples in [a, b); other drives active there are nuisance terms.
  std::vector<Measurement> interval(long a, long b, const std::vector<size_t>& targets,
                                    DemodReport* report = nullptr) const;

 private:
  const RecordingInfo& info_;
  const std::vector<double>& y_;
  DemodOptions opt_;
  double line_ = 50;
  std::map<std::string, std::vector<int>> chans_;
  std::vector<std::vector<std::pair<long, long>>> bad_;
  std::vector<EmitterRef> span_source_;                 // with a layout: per span
  std::vector<std::vector<SensorIndex>> span_receivers_;  // with a layout: per span, per receiver
};


CouplingSet demodulate(const RecordingInfo& info, const std::vector<double>& samples,
                       const DemodOptions& options = {}, DemodReport* report = nullptr);

}  // namespace opmloc
