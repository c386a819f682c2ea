// opmloc/tracking/track_tsv.cpp — the track file (TSV, tracker.h's write_track): one row
// per window and sensor, numbers by std::to_chars.
#include <charconv>
#include <string>

#include "io/file_util.h"
#include "tracking/tracker.h"

namespace opmloc {

namespace {

// printf("%.<precision>f" / "%.<precision>g", v) appended: std::to_chars is specified as
// that printf conversion (same digits), without the format parsing and locale.
void append_number(std::string* out, double v, std::chars_format fmt, int precision) {
  char buf[64];
  const std::to_chars_result r = std::to_chars(buf, buf + sizeof buf, v, fmt, precision);
  out->append(buf, r.ptr);
}

void append_int(std::string* out, int v) {
  char buf[16];
  out->append(buf, std::to_chars(buf, buf + sizeof buf, v).ptr);
}

void append_row(std::string* out, const Layout& L, const TrackRowOut& r) {
  const Mat3d& R = r.pose.R;
  append_number(out, r.time, std::chars_format::fixed, 4);
  *out += '\t';
  *out += L.sensor(r.sensor).id;
  const double v[12] = {r.pose.position(0), r.pose.position(1), r.pose.position(2), R(0, 0), R(1, 0), R(2, 0),
                        R(0, 1), R(1, 1), R(2, 1), R(0, 2), R(1, 2), R(2, 2)};
  for (double x : v) {
    *out += '\t';
    append_number(out, x, std::chars_format::fixed, 9);
  }
  *out += '\t';
  *out += to_string(r.status);
  const double g[3] = {std::sqrt(r.covariance.block<3, 3>(0, 0).trace()),
                       std::sqrt(r.covariance.block<3, 3>(3, 3).trace()), r.nis};
  for (double x : g) {
    *out += '\t';
    append_number(out, x, std::chars_format::general, 4);
  }
  for (int k : {r.nis_dof, r.accepted, r.rejected}) {
    *out += '\t';
    append_int(out, k);
  }
  *out += '\n';
}

}  // namespace

void write_track(const std::string& path, const Layout& L, const TrackResult& res) {
  std::string out =
      "time\tid\tpx\tpy\tpz\texx\texy\texz\teyx\teyy\teyz\tezx\tezy\tezz\tstatus\tpos_std\tori_std\tnis\tnis_dof\taccepted\trejected\n";
  out.reserve(out.size() + 200 * res.rows.size());
  for (const auto& r : res.rows) append_row(&out, L, r);
  write_text_file(path, out);
}

}  // namespace opmloc
