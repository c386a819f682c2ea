// opmloc/io/fif_writer.h — a FIF raw file rewritten with new samples and annotations
// (`opmloc clean`'s output), everything else carried over tag by tag.
//
// The input's tags are copied in their order with sequential next pointers (the tag
// directory, whose offsets no longer hold, is dropped and its pointer set to "none", so
// readers scan the file, as MNE does for the files it writes). In the raw data buffers,
// the samples of the channels being replaced are rewritten in the file's own storage type
// and calibration (value / (range x cal), rounded and clamped for integer types); a sample
// whose value did not change keeps its original bytes, and other channels are untouched.
//
// Annotations are written as MNE writes them (FIFFB_MNE_ANNOTATIONS before the raw data:
// onsets and onset + duration as float arrays in seconds from the measurement's time 0,
// i.e. including the file's first sample, the descriptions as a ':'-separated list, the
// measurement date when the file has one, and the channel names as JSON); annotations the
// file already had are kept, merged into the one block.
#pragma once

#include <string>
#include <vector>

#include "io/fif_reader.h"

namespace opmloc {

struct FifAnnotation {
  double onset = 0;     ///< s from the first sample of the file's data
  double duration = 0;  ///< s
  std::string description;
  std::vector<std::string> channels;  ///< channel names (empty: every channel)
};

/// The bytes of the new file. `data` is [samples, channels] as read_fif_raw returns it
/// (calibrated); `replace[c]` says which channels take their samples from it. Throws
/// InputError "what: reason" for a file it cannot rewrite (shape mismatch, ...).
std::string rewrite_fif_raw(const std::string& bytes, const std::string& what, const std::vector<double>& data,
                            const std::vector<char>& replace, const std::vector<FifAnnotation>& annotations);
/// The same with the file already parsed (`raw` = parse_fif_raw(bytes, what)).
std::string rewrite_fif_raw(const std::string& bytes, const FifRaw& raw, const std::string& what,
                            const std::vector<double>& data, const std::vector<char>& replace,
                            const std::vector<FifAnnotation>& annotations);

/// A new FIF raw file (for a recording that was not a FIF, e.g. a FIL/BIDS one cleaned):
/// file id, measurement info (channel count, sampling rate, line frequency when > 0, the
/// channels' info structs, the bad channels, and MNE's extended channel info blocks with
/// the full names when a name exceeds the struct's 15 characters), the annotations, then
/// the raw data as float32 buffers of at most one second (first sample 0). `channels[c]`
/// gives name, kind, coil type, unit and loc; range and cal are written as given and the
/// samples stored as value / (range x cal). MNE reads it with mne.io.read_raw_fif.
/// Throws InputError "what: reason" for a shape mismatch, a bad rate or name.
struct NewFifRaw {
  double sample_rate = 0, line_frequency = 0;  ///< Hz
  std::vector<FifChannel> channels;
  long samples = 0;
  const std::vector<double>* data = nullptr;   ///< [samples, channels], SI
  std::vector<std::string> bads;               ///< channel names
};
std::string new_fif_raw(const NewFifRaw& raw, const std::vector<FifAnnotation>& annotations, const std::string& what);

}  // namespace opmloc
