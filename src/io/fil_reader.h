// opmloc/io/fil_reader.h — a FIL/BIDS OPM recording (the UCL/FIL system, SPM's and MNE's
// read_raw_fil format): `<root>_meg.bin` holds the samples, big-endian float32 (or
// float64: `precision`), sample-major (all channels of one sample, then the next);
// `<root>_channels.tsv` names the channels in that order (`name`, `type` MEGMAG / TRIG /
// ..., `units` fT / pT / nT / T / V / ..., optional `status` good / bad); `<root>_meg.json`
// gives `SamplingFrequency` (Hz) and optionally `PowerLineFrequency`.
#pragma once

#include <string>
#include <vector>

namespace opmloc {

struct FilRaw {
  double sample_rate = 0, line_frequency = 0;
  std::vector<std::string> names, types, status;
  long samples = 0;
  std::vector<double> data;  ///< [samples, channels], SI (T for magnetometers)
};

/// `bin` must end in `_meg.bin`; the sidecars are found beside it. Throws InputError
/// naming the file and key.
FilRaw read_fil_raw(const std::string& bin, const std::string& precision = "single");
/// The same from the three files' contents; `root` is the path without `_meg.bin` (errors
/// name root + suffix). The parser the fuzzer drives.
FilRaw parse_fil_raw(const std::string& bin_bytes, const std::string& channels_tsv, const std::string& meg_json,
                     const std::string& root, const std::string& precision = "single");

/// Writes a FIL/BIDS recording (float32, fT for magnetometers): the round trip of the
/// tests and the format of `opmloc export --format fil` data users may want.
void write_fil_raw(const std::string& bin, const FilRaw& raw);

}  // namespace opmloc
