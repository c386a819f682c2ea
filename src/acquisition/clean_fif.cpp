// `opmloc clean` for vendor files: the layout's channels of a vendor's samples cleaned,
// the result written back into a copy of the FIF file.
#include <map>

#include "acquisition/clean.h"
#include "io/fif_reader.h"
#include "io/fif_writer.h"
#include "io/file_util.h"

namespace opmloc {

VendorClean clean_vendor(const VendorSamples& v, const Layout& L, const ScheduleFile& schedule,
                         const RawInputOptions& input, const CleanOptions& options, const std::string& what,
                         const std::string& schedule_what) {
  VendorClean out;
  RawInputOptions in = input;
  in.warnings = &out.warnings;
  std::vector<double> picked;
  const RecordingInfo info = vendor_recording(v, L, schedule, in, what, schedule_what, &picked);
  out.report = clean_recording(info, &picked, options);
  // The picked channels' columns in the vendor's samples.
  std::map<std::string, size_t> col;
  for (size_t c = 0; c < v.names.size(); ++c) col.emplace(v.names[c], c);
  const size_t C = v.names.size(), M = info.channels.size();
  std::vector<size_t> cols(M);
  for (size_t k = 0; k < M; ++k) {
    const RecChannel& ch = info.channels[k];
    cols[k] = col.at(L.channel_name(L.sensor_index(ch.sensor, what), ch.axis));
  }
  out.samples = *v.data;
  out.replaced.assign(C, 0);
  for (size_t k = 0; k < M; ++k) {
    out.replaced[cols[k]] = 1;
    for (long n = 0; n < v.samples; ++n) out.samples[n * C + cols[k]] = picked[n * M + k];
  }
  for (const CleanAnnotation& a : out.report.annotations) {
    VendorClean::Annotation b{a.start / v.sample_rate, (a.stop - a.start) / v.sample_rate, a.description, {}};
    for (int k : a.channels) b.channels.push_back(v.names[cols[k]]);
    out.annotations.push_back(std::move(b));
  }
  return out;
}

CleanReport clean_fif_file(const std::string& input, const std::string& layout, const std::string& schedule,
                           const RawInputOptions& raw, const CleanOptions& options, const std::string& output,
                           std::vector<std::string>* warnings) {
  if (layout.empty()) throw InputError(input + ": layout: a FIF file needs the layout (its channel names)");
  if (schedule.empty()) throw InputError(input + ": schedule: a FIF file needs the drive program (opmloc.schedule/1)");
  const std::string bytes = read_file(input);
  const FifRaw F = parse_fif_raw(bytes, input);
  const Layout L = read_layout(layout);
  const ScheduleFile S = read_schedule(schedule, L);
  VendorSamples v;
  for (const auto& c : F.channels) v.names.push_back(c.name);
  v.sample_rate = F.sample_rate;
  v.samples = F.samples;
  v.data = &F.data;
  v.gaps = F.skips;
  VendorClean vc = clean_vendor(v, L, S, raw, options, input, schedule);
  std::vector<FifAnnotation> an;
  for (const auto& a : vc.annotations) an.push_back({a.onset, a.duration, a.description, a.channels});
  write_binary_file(output, rewrite_fif_raw(bytes, input, vc.samples, vc.replaced, an));
  if (warnings) warnings->insert(warnings->end(), vc.warnings.begin(), vc.warnings.end());
  return vc.report;
}

}  // namespace opmloc
