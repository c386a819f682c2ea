#include "acquisition/span_check.h"

#include "io/file_util.h"

namespace opmloc {

std::string short_drive(const RecordingInfo& info, const SpanCheck& c) {
  const double fs = info.sample_rate;
  for (const Span& s : info.schedule)
    for (const Drive& d : s.drives) {
      if (!(d.frequency > 0) || !(fs > 0)) continue;
      const double held = ((d.stop - d.start) / fs - c.settle) * d.frequency;
      if (held < c.min_cycles)
        return strformat("source %s, coil %d: a drive of %.3g s at %.4g Hz holds %.2f carrier cycles after %.0f ms of "
                         "settling (at least %.1f needed to demodulate it); lengthen the spans "
                         "(duration_per_source) or raise the carriers",
                         s.source.c_str(), d.coil, (d.stop - d.start) / fs, d.frequency, held, c.settle * 1e3,
                         c.min_cycles);
    }
  return "";
}

}  // namespace opmloc
