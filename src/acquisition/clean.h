// opmloc/acquisition/clean.h — the localization drives out of the MEG data (`opmloc clean`).
//
// The demodulator's design, then a subtraction. The recording's emission timeline is cut
// into windows (at every drive start and stop, longer stretches in slices of at least
// `slice`, where each drive's amplitude may vary as a polynomial); in each window, every channel is fitted by least squares with
//   y(t) = sum_d (I_d r_d(t) + Q_d q_d(t)) + slow(t),
// r_d, q_d the in-phase and quadrature of every drive active in the window (any source:
// sensors' own coils, fixed coils, head coils), slow(t) the nuisance: Legendre
// polynomials over the window, line harmonics and sinusoids below the window's lowest
// carrier (the brain band), all fitted jointly, on the samples outside the settling after
// every switch. Only the drive part is subtracted: the nuisance (the brain signal, the
// drift, the line) stays in the data.
//
// The subtraction is the fitted drives as the receiver saw them, switching transients
// included: per sensor, the drive model (I, Q) of every window is turned into the
// drive's complex amplitude at the source, a = (I - iQ) / G_r(f), with G_r the sensor's
// estimated response (response.h: a delay and a first-order low-pass, realised as a
// bilinear filter, whose exact steady-state gain is G_r), and the drives rebuilt at the
// source, delayed and low-passed through that response: the steady state matches the fit
// exactly, and the transients after every switch (the drive starting, stopping, a code
// chip) are those of the identified response.
//
// What cannot be removed: the noise at the carriers themselves (the fit takes out its
// projection on the drives, 2 parameters per drive and window), and the samples a sensor
// records while it emits (its channels are left as they are and marked).
//
// Marked (CleanReport::annotations): each emitting sensor's own channels over its spans
// (the settling after included), channels beyond the linear range, and channels a
// window could not fit (too few valid samples). Samples flagged "blind" or "dead" are left
// untouched; every other sample of a channel is cleaned.
#pragma once

#include <complex>
#include <functional>
#include <string>
#include <vector>

#include "acquisition/demodulator.h"
#include "acquisition/raw_input.h"
#include "acquisition/recording.h"
#include "acquisition/response.h"

namespace opmloc {

struct CleanOptions {
  DemodOptions demod;            ///< the identification of the response (its settling, priors)
  int poly_degree = 3;           ///< Legendre polynomials per window (drift)
  int harmonics = 5;             ///< line-frequency harmonics in the nuisance
  double line_frequency = 0;     ///< Hz; 0: from the recording, else 50
  bool slow_sinusoids = true;    ///< nuisance sinusoids (multiples of 1 / window) below the lowest carrier
  int max_slow_sinusoids = 16;   ///< at most this many
  double slice = 1.0;            ///< s: longer emissions are fitted in slices this long (at least)
  /// In a slice of a longer emission the sources may move: each drive's amplitude is a
  /// polynomial of this degree over the slice (a drive that fits its window: constant).
  int envelope_degree = 3;
  double min_window = 0.1;       ///< s: shorter pieces are merged into a neighbour
  /// The drive's component in quadrature with the estimated response is subtracted only
  /// beyond this many sigmas (else it is noise: subtracting it would add noise).
  double quadrature_sigmas = 2.0;
  double annotate_settle_s = 0;  ///< s marked after an emitter's span (0: the response's settling)
  std::function<void(double fraction)> progress;
  /// Throws InputError naming the field for an out-of-range value.
  void validate() const;
};

struct CleanAnnotation {
  long start = 0, stop = 0;      ///< samples, [start, stop)
  std::string description;       ///< starts with "BAD_"
  std::vector<int> channels;     ///< indices into RecordingInfo::channels
};

struct CleanReport {
  int windows = 0;
  long channel_fits = 0, channel_fits_skipped = 0;
  /// Fitted drive amplitudes (drive x channel x window) and those above 5 sigma; a
  /// schedule that matches its recording has a good share above (a warning says when
  /// fewer than 5 % are).
  long drive_fits = 0, significant_fits = 0;
  double settle_s = 0;           ///< settling left out of the fits after every switch
  double removed_rms = 0;        ///< T, rms of what was subtracted (cleaned samples)
  double seconds = 0;
  std::string response = "not estimated";
  ResponseEstimate response_estimate;
  std::vector<CleanAnnotation> annotations;
  std::vector<std::string> warnings;
};

/// Removes every drive of `info.schedule` from `samples` ([samples, channels] of
/// info.channels, T), in place. Throws InputError for bad options or a sample count that
/// does not match.
CleanReport clean_recording(const RecordingInfo& info, std::vector<double>* samples, const CleanOptions& options = {});

/// The steady-state complex gain of the response the cleaner realises for a receiver: a
/// delay of `delay` s and a bilinear first-order low-pass of cut-off 1 / nu (nu 0: flat)
/// at sample rate fs, at frequency f (Hz). Exposed for the tests.
std::complex<double> realised_gain(double f, double delay, double nu, double fs);

}  // namespace opmloc

namespace opmloc {

/// Cleaning a vendor's samples (a FIF file's, an mne.io.Raw's): the layout's channels
/// picked by name, the schedule placed at time 0 (vendor_recording, raw_input.h), the
/// drives removed from those channels in `v.data`'s copy `out` ([samples, names], every
/// other channel as it was), and the annotations with the file's channel names.
struct VendorClean {
  std::vector<double> samples;          ///< [samples, names]
  std::vector<char> replaced;           ///< per name: a layout channel, cleaned
  struct Annotation {
    double onset = 0, duration = 0;     ///< s from the first sample
    std::string description;
    std::vector<std::string> channels;  ///< names
  };
  std::vector<Annotation> annotations;
  CleanReport report;
  std::vector<std::string> warnings;    ///< missing channels etc.
};
VendorClean clean_vendor(const VendorSamples& v, const Layout& layout, const ScheduleFile& schedule,
                         const RawInputOptions& input, const CleanOptions& options, const std::string& what,
                         const std::string& schedule_what);

/// `opmloc clean` on a FIF file: reads `input`, cleans it, writes `output` (atomically) as
/// a copy of the input with the cleaned samples and the annotations (io/fif_writer.h).
CleanReport clean_fif_file(const std::string& input, const std::string& layout, const std::string& schedule,
                           const RawInputOptions& raw, const CleanOptions& options, const std::string& output,
                           std::vector<std::string>* warnings);

/// `opmloc clean` on a FIL/BIDS recording (`input` ends in _meg.bin; io/fil_reader.h):
/// reads it, cleans it, writes `output` (atomically) as a new FIF raw file (io/fif_writer.h
/// new_fif_raw): every channel, float32, in SI; magnetometers with the layout's nominal
/// position and sensing axis as loc; the _channels.tsv's bad channels as the FIF's bads
/// (left as they are); the annotations. The input's three files are only read.
CleanReport clean_fil_file(const std::string& input, const std::string& layout, const std::string& schedule,
                           const RawInputOptions& raw, const CleanOptions& options, const std::string& output,
                           std::vector<std::string>* warnings);

}  // namespace opmloc
