// `opmloc clean` for vendor files: the layout's channels of a vendor's samples cleaned,
// the result written back into a copy of the FIF file, or, for a FIL/BIDS recording, into
// a new FIF file.
#include <map>

#include "acquisition/clean.h"
#include "io/layout_json.h"
#include "io/fif_reader.h"
#include "io/fif_writer.h"
#include "io/fil_reader.h"
#include "io/file_util.h"
#include "math/stage_timer.h"

namespace opmloc {

VendorClean clean_vendor(const VendorSamples& v, const Layout& L, const ScheduleFile& schedule,
                         const RawInputOptions& input, const CleanOptions& options, const std::string& what,
                         const std::string& schedule_what) {
  StageTimer t_all("clean: vendor samples in and out (clean included)");
  VendorClean out;
  RawInputOptions in = input;
  in.warnings = &out.warnings;
  std::vector<double> picked;
  StageTimer t_in("clean: the layout's channels picked, flags");
  const RecordingInfo info = vendor_recording(v, L, schedule, in, what, schedule_what, &picked);
  t_in.stop();
  out.report = clean_recording(info, &picked, options);
  StageTimer t_out("clean: cleaned channels put back");
  // The picked channels' columns in the vendor's samples.
  std::map<std::string, size_t> col;
  for (size_t c = 0; c < v.names.size(); ++c) col.emplace(v.names[c], c);
  const size_t C = v.names.size(), M = info.channels.size();
  std::vector<size_t> cols(M);
  for (size_t k = 0; k < M; ++k) {
    const RecChannel& ch = info.channels[k];
    cols[k] = col.at(L.channel_name(L.sensor_index(ch.sensor, what), ch.axis));
  }
  out.replaced.assign(C, 0);
  for (size_t k = 0; k < M; ++k) out.replaced[cols[k]] = 1;
  // Row by row: a column at a time would stride through the whole file once per channel.
  resize_large(&out.samples, v.data->size());
  for (long n = 0; n < v.samples; ++n) {
    const double* in = v.data->data() + static_cast<size_t>(n) * C;
    double* row = out.samples.data() + static_cast<size_t>(n) * C;
    std::copy(in, in + C, row);
    for (size_t k = 0; k < M; ++k) row[cols[k]] = picked[static_cast<size_t>(n) * M + k];
  }
  for (const CleanAnnotation& a : out.report.annotations) {
    VendorClean::Annotation b{a.start / v.sample_rate, (a.stop - a.start) / v.sample_rate, a.description, {}};
    for (int k : a.channels) b.channels.push_back(v.names[cols[k]]);
    out.annotations.push_back(std::move(b));
  }
  return out;
}

namespace {

std::vector<FifAnnotation> fif_annotations(const VendorClean& vc) {
  std::vector<FifAnnotation> an;
  for (const auto& a : vc.annotations) an.push_back({a.onset, a.duration, a.description, a.channels});
  return an;
}

// A FIL channel as a FIF channel: MEGMAG a magnetometer (MEGREFMAG a reference one) (the layout's coil type, else
// MNE's QuSpin type 8002; loc the layout's nominal position and sensing axis as ez),
// TRIG a stimulus channel, EEG an electrode, anything else miscellaneous.
FifChannel fif_channel(const std::string& name, const std::string& type, const Layout& L,
                       const std::map<std::string, std::pair<SensorIndex, int>>& of_name) {
  FifChannel c;
  c.name = name;
  if (type == "MEGMAG" || type == "MEGREFMAG") {
    c.kind = type == "MEGMAG" ? 1 : 301;  // FIFFV_MEG_CH, FIFFV_REF_MEG_CH
    c.unit = 112;  // FIFF_UNIT_T
    c.coil_type = L.default_model.coil_type.value_or(8002);
    const auto it = of_name.find(name);
    if (it != of_name.end()) {
      const Element& e = L.sensor(it->second.first);
      const SensorModel& m = e.model;
      if (m.coil_type) c.coil_type = *m.coil_type;
      const Vec3d ez = (e.pose.R * m.measure_axes[it->second.second]).normalized();
      const Vec3d ex = ez.unitOrthogonal(), ey = ez.cross(ex);
      for (int k = 0; k < 3; ++k) {
        c.loc[k] = static_cast<float>(e.pose.position[k]);
        c.loc[3 + k] = static_cast<float>(ex[k]);
        c.loc[6 + k] = static_cast<float>(ey[k]);
        c.loc[9 + k] = static_cast<float>(ez[k]);
      }
    }
  } else {
    c.kind = type == "TRIG" ? 3 : type == "EEG" ? 2 : 502;  // FIFFV_STIM_CH, FIFFV_EEG_CH, FIFFV_MISC_CH
    c.coil_type = type == "EEG" ? 1 : 0;
    c.unit = 107;  // FIFF_UNIT_V
  }
  return c;
}

}  // namespace

CleanReport clean_fil_file(const std::string& input, const std::string& layout, const std::string& schedule,
                           const RawInputOptions& raw, const CleanOptions& options, const std::string& output,
                           std::vector<std::string>* warnings) {
  if (layout.empty()) throw InputError(input + ": layout: a FIL recording needs the layout (its channel names)");
  if (schedule.empty()) throw InputError(input + ": schedule: a FIL recording needs the drive program (opmloc.schedule/1)");
  const FilRaw B = read_fil_raw(input);
  const Layout L = read_layout(layout);
  const ScheduleFile S = read_schedule(schedule, L);
  std::vector<std::string> notes;
  const VendorSamples v = fil_vendor_samples(B, input, &notes);
  VendorClean vc = clean_vendor(v, L, S, raw, options, input, schedule);
  std::map<std::string, std::pair<SensorIndex, int>> of_name;
  for (int s = 0; s < L.num_sensors(); ++s)
    for (int a = 0; a < L.sensor(SensorIndex(s)).model.n(); ++a)
      of_name.emplace(L.channel_name(SensorIndex(s), a), std::pair{SensorIndex(s), a});
  NewFifRaw f;
  f.sample_rate = B.sample_rate;
  f.line_frequency = B.line_frequency;
  f.samples = B.samples;
  f.data = &vc.samples;
  for (size_t c = 0; c < B.names.size(); ++c) {
    f.channels.push_back(fif_channel(B.names[c], c < B.types.size() ? B.types[c] : "", L, of_name));
    if (c < B.status.size() && B.status[c] == "bad") f.bads.push_back(B.names[c]);
  }
  write_binary_file(output, new_fif_raw(f, fif_annotations(vc), output));
  if (warnings) {
    warnings->insert(warnings->end(), notes.begin(), notes.end());
    warnings->insert(warnings->end(), vc.warnings.begin(), vc.warnings.end());
  }
  return vc.report;
}

CleanReport clean_fif_file(const std::string& input, const std::string& layout, const std::string& schedule,
                           const RawInputOptions& raw, const CleanOptions& options, const std::string& output,
                           std::vector<std::string>* warnings) {
  if (layout.empty()) throw InputError(input + ": layout: a FIF file needs the layout (its channel names)");
  if (schedule.empty()) throw InputError(input + ": schedule: a FIF file needs the drive program (opmloc.schedule/1)");
  StageTimer t_read("clean: read FIF, layout, schedule");
  const std::string bytes = read_file(input);
  const FifRaw F = parse_fif_raw(bytes, input);
  const Layout L = read_layout(layout);
  const ScheduleFile S = read_schedule(schedule, L);
  t_read.stop();
  VendorSamples v;
  for (const auto& c : F.channels) v.names.push_back(c.name);
  v.sample_rate = F.sample_rate;
  v.samples = F.samples;
  v.data = &F.data;
  v.gaps = F.skips;
  VendorClean vc = clean_vendor(v, L, S, raw, options, input, schedule);
  StageTimer t_write("clean: write FIF");
  write_binary_file(output, rewrite_fif_raw(bytes, F, input, vc.samples, vc.replaced, fif_annotations(vc)));
  t_write.stop();
  if (warnings) warnings->insert(warnings->end(), vc.warnings.begin(), vc.warnings.end());
  return vc.report;
}

}  // namespace opmloc
