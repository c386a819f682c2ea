// opmloc/acquisition/demodulator.h — recording -> couplings (`opmloc demodulate`).
//
// For every span (one source) and every receiver channel of its zone, ordinary least
// squares on the span's samples with the model
//   y(t) = sum_j (I_j r_j(t) + Q_j q_j(t)) + sum_k d_k P_k(t) + sum_h (a_h cos + b_h sin)(2 pi h f_line t)
// r_j the known drive of coil j normalised to its nominal current and q_j the same drive
// 90 degrees behind: (I_j, Q_j) is the complex amplitude of the coupling as the receiver
// saw it (response.h); P_k Legendre polynomials over the span (static offset and drift;
// for tdm the off slot pins them down: the off-slot subtraction of claim 4), and
// line-frequency harmonics (ambient rejection); drives of other sources active in the
// interval are nuisance columns too.
//
// Left out of every fit: the settling after every switch of the drives (drive starts and
// stops, code chips, the edges of flagged runs) — the chain's delay plus a few time
// constants of its low-pass, as estimated — and per channel the flagged samples (blind,
// nonlinear, saturated, dead). sigma comes from the residuals, s^2 (X^T X)^-1 with
// s^2 = RSS / (N - p), and is scaled at each carrier by the noise's spectral shape there
// (1/f noise makes low carriers noisier than the broadband residual says), measured on
// sidebands of the carriers in the identification pass.
//
// Passes (demodulate()): (1) identification on a subset of the spans with a conservative
// settling: the noise shape and a first response; (2) every span with the settling of
// that response; (3) the response fitted to the phases of every span; (4) the couplings
// corrected with it: c = Re(Z e^{-i theta}) / |H|, sigma including the response's
// uncertainty. Written beside each coupling: the raw quadrature Q.
#pragma once

#include <functional>
#include <map>
#include <set>
#include <memory>
#include <string>
#include <vector>

#include "acquisition/recording.h"
#include "acquisition/recording_flags.h"
#include "acquisition/response.h"
#include "io/coupling_set.h"
#include "io/layout.h"

namespace opmloc {

struct DemodOptions {
  int poly_degree = 3;         ///< drift polynomial per span
  int harmonics = 5;           ///< line-frequency harmonics removed
  double line_frequency = 0;   ///< Hz; 0: from the recording (simulation) or 50
  double min_valid_fraction = 0.5;  ///< fewer valid samples in a span: channel dropped
  double settle_ms = 0;        ///< ms left out after every switch (0: from the response)
  bool no_response = false;    ///< skip the response estimation (in-phase, uncorrected)
  double delay_prior = 1e-3;   ///< s, prior std of a receiver's delay beyond the common one
  double settle_time_constants = 6;  ///< of the slowest estimated low-pass, after the delay
  double probe_settle_ms = 20; ///< settling of the identification pass
  int probe_groups = 24;       ///< spans (groups) used by the identification pass, at most
  /// A drive holding less than a carrier cycle once settled (acquisition/span_check.h),
  /// or a carrier amplitude whose variance the span's other columns (drift polynomial,
  /// line terms, other drives) inflate beyond max_carrier_inflation, is refused
  /// (InputError saying why); true: demodulated anyway, with a warning. Measured on 64
  /// sensors behind 100-200 Hz low-passes (fdm): 0.07-0.075 s per source inflate by
  /// 2e3-7e4 and localize with errors beyond 3 x their std while ok; 0.078-0.1 s by
  /// 6-270 and stay within 2.4 x; the default protocols and plans by at most 2.
  bool allow_short_spans = false;
  double max_carrier_inflation = 1000;
  std::function<void(double fraction)> progress;  ///< optional, once per span (from the calling thread)
  /// Threads over independent spans and pairs (0: OPMLOC_JOBS, else 2; io/parallel.h).
  /// The result does not depend on it: sums are formed in span order.
  int jobs = 0;
  /// Throws InputError naming the field for an out-of-range value.
  void validate() const;
};

struct DemodReport {
  int pairs = 0;               ///< written
  int pairs_dropped = 0;       ///< a receiver channel had too few valid samples
  long samples_excluded = 0;   ///< flagged samples left out of the regressions
  double seconds = 0;
  std::string response = "not estimated";  ///< what the response estimation identified
  double settle_s = 0;         ///< settling left out after every switch
  /// The largest variance inflation of a carrier amplitude by the span's other columns
  /// (drift polynomial, line terms, other drives): 1 orthogonal; large when a span holds
  /// too few cycles of its carrier to tell it from the drift.
  double carrier_inflation = 1;
  std::vector<std::string> warnings;
};

/// The drive of coil d at sample n normalised to its nominal current (the regressor
/// whose coefficient is the coupling); 0 outside [start, stop).
double drive_regressor(const Drive& d, long n, double fs);

/// One pair's demodulated complex amplitudes, before the response correction.
struct RawCoupling {
  size_t span = 0;
  std::string source, receiver;
  EmitterRef source_ref;
  SensorIndex receiver_ref;
  int n = 0, m = 0;
  std::vector<double> frequency;      ///< Hz, per coil
  Eigen::MatrixXd I, Q;               ///< n x m (T per nominal current)
  std::vector<Eigen::MatrixXd> cov;   ///< per axis: covariance (2m x 2m) of (I_0..I_m-1, Q_0..Q_m-1)
  std::vector<int> no_reading;        ///< axes whose channel could not be fitted (written as no reading)
};

struct NoiseShape;  // acquisition/noise_shape.h

/// Demodulation of arbitrary intervals of one recording (the tracker's sliding windows).
class Demodulator {
 public:
  /// With a layout, every measurement comes out resolved against it (source_ref,
  /// receiver_ref), the span's ids looked up once here.
  Demodulator(const RecordingInfo& info, const std::vector<double>& samples,
              const DemodOptions& options = {}, const Layout* layout = nullptr);
  ~Demodulator();

  /// The identification pass: noise shape and response from a subset of the spans.
  void identify(DemodReport* report = nullptr);
  /// Replaces the response (e.g. refitted on every span).
  void set_response(const ResponseEstimate& r);
  const ResponseEstimate& response() const { return response_; }
  /// Settling (samples) left out after every switch with the current response.
  long settle_samples() const;

  /// Couplings of the spans `targets` (indices into info.schedule, all emitting over
  /// [a, b)) from the samples in [a, b), response-corrected; other drives active there
  /// are nuisance terms. `phases` (optional) accumulates the phase sums of these fits.
  std::vector<Measurement> interval(long a, long b, const std::vector<size_t>& targets,
                                    DemodReport* report = nullptr,
                                    std::map<std::string, std::map<double, PhaseSums>>* phases = nullptr) const;

  /// The raw complex amplitudes of [a, b) with `settle` samples left out after switches.
  std::vector<RawCoupling> raw_interval(long a, long b, const std::vector<size_t>& targets, long settle,
                                        DemodReport* report) const;
  /// The coupling of a raw pair, corrected with the current response.
  Measurement correct(const RawCoupling& raw) const;
  static void add_phases(const RawCoupling& raw, std::map<std::string, std::map<double, PhaseSums>>* phases);

 private:
  struct Design;
  /// Samples x channels of one fit, row-major as the recording is stored.
  using SampleMatrix = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
  struct ChannelFit;
  Design design(long a, long b, const std::vector<size_t>& targets, long settle, bool sidebands) const;
  void design_columns(Design* d, const std::vector<size_t>& targets, long settle, std::vector<long>* edges) const;
  void fill_design(Design* d, const std::vector<size_t>& targets) const;
  void add_sidebands(Design* d) const;
  void add_band_probes(Design& d, const std::set<double>& taken, double df, std::vector<double>* sf) const;
  static double carrier_inflation(const Design& d);
  std::vector<RawCoupling> fit(const Design& d, const std::vector<size_t>& targets, long settle,
                               DemodReport* report, NoiseShape* accumulate) const;
  std::vector<int> target_channels(const std::vector<size_t>& targets, std::map<int, int>* col_of) const;
  SampleMatrix channel_samples(const Design& d, const std::vector<int>& span_ch, long settle,
                                  std::vector<std::vector<long>>* excluded) const;
  std::vector<ChannelFit> fit_channels(const Design& d, const std::vector<int>& span_ch, long settle,
                                       DemodReport* report, NoiseShape* accumulate) const;
  std::vector<RawCoupling> assemble(const Design& d, const std::vector<size_t>& targets,
                                    const std::vector<ChannelFit>& fits, const std::map<int, int>& col_of,
                                    DemodReport* report) const;

  const RecordingInfo& info_;
  const std::vector<double>& y_;
  DemodOptions opt_;
  double line_ = 50;
  std::map<std::string, std::vector<int>> chans_;
  std::vector<std::vector<std::pair<long, long>>> bad_;
  std::vector<EmitterRef> span_source_;                 // with a layout: per span
  std::vector<std::vector<SensorIndex>> span_receivers_;  // with a layout: per span, per receiver
  ResponseEstimate response_;
  std::unique_ptr<NoiseShape> noise_;
};

/// Adds one warning to the report counting the expected exclusions (FlagSummary::driven).
void note_driven_exclusions(const RecordingInfo& info, DemodReport* report);

/// Channel health first (acquisition/channel_health.h: dead channels, dropouts and flat
/// tops left out, the faults among them as diagnostics), then every span. `layout`
/// (optional) lets the health check predict the drives' field at each channel.
CouplingSet demodulate(const RecordingInfo& info, const std::vector<double>& samples,
                       const DemodOptions& options = {}, DemodReport* report = nullptr,
                       const Layout* layout = nullptr);

}  // namespace opmloc
