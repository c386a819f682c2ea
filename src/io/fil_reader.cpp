#include "io/fil_reader.h"

#include <cmath>
#include <cstdint>
#include <cstring>
#include <set>
#include <sstream>

#include "io/big_endian.h"
#include "io/file_guard.h"
#include "io/file_util.h"
#include "io/json_util.h"

namespace opmloc {

namespace {

std::string root_of(const std::string& bin) {
  const std::string suffix = "_meg.bin";
  if (bin.size() <= suffix.size() || !ends_with(bin, suffix))
    throw InputError(bin + ": a FIL recording's samples file must end in _meg.bin");
  return bin.substr(0, bin.size() - suffix.size());
}

double unit_scale(const std::string& u, const std::string& where) {
  if (u == "T") return 1.0;
  if (u == "nT") return 1e-9;
  if (u == "pT") return 1e-12;
  if (u == "fT") return 1e-15;
  if (u == "V" || u == "n/a" || u.empty()) return 1.0;
  if (u == "mV") return 1e-3;
  if (u == "uV" || u == "µV") return 1e-6;
  throw InputError(where + ": units: unknown unit \"" + u + "\" (expected T, nT, pT, fT, V, mV, uV)");
}

// The channels table: one row per channel, columns by header name.
void parse_channels(const std::string& text, const std::string& path, FilRaw* out, std::vector<double>* scale) {
  std::istringstream in(text);
  std::string line;
  if (!std::getline(in, line)) throw InputError(path + ": empty");
  std::vector<std::string> head;
  std::stringstream hs(line);
  for (std::string c; std::getline(hs, c, '\t');) head.push_back(c.substr(0, c.find_last_not_of("\r") + 1));
  auto col = [&](const std::string& n) {
    for (size_t k = 0; k < head.size(); ++k)
      if (head[k] == n) return static_cast<int>(k);
    return -1;
  };
  const int name = col("name"), type = col("type"), units = col("units"), status = col("status");
  if (name < 0 || units < 0) throw InputError(path + ": header: expected the columns name and units");
  for (int ln = 2; std::getline(in, line); ++ln) {
    if (line.find_first_not_of(" \t\r") == std::string::npos) continue;
    std::vector<std::string> c;
    std::stringstream ls(line);
    for (std::string v; std::getline(ls, v, '\t');) c.push_back(v.substr(0, v.find_last_not_of("\r") + 1));
    if (static_cast<int>(c.size()) <= std::max(name, units))
      throw InputError(path + ": line " + std::to_string(ln) + ": too few columns");
    out->names.push_back(c[name]);
    out->types.push_back(type >= 0 && type < static_cast<int>(c.size()) ? c[type] : "");
    out->status.push_back(status >= 0 && status < static_cast<int>(c.size()) ? c[status] : "good");
    scale->push_back(unit_scale(c[units], path + ": line " + std::to_string(ln)));
  }
  if (out->names.empty()) throw InputError(path + ": no channels");
  std::set<std::string> seen;  // how the layout picks channels: unique, printable, non-empty
  for (size_t k = 0; k < out->names.size(); ++k) {
    const std::string where = path + ": channel " + std::to_string(k + 1) + ": name";
    const std::string why = name_problem(out->names[k]);
    if (!why.empty()) throw InputError(where + ": " + why);
    if (!seen.insert(out->names[k]).second) throw InputError(where + ": \"" + out->names[k] + "\" is not unique");
    if (out->status[k] != "good" && out->status[k] != "bad" && !out->status[k].empty() && out->status[k] != "n/a")
      throw InputError(path + ": channel " + std::to_string(k + 1) + ": status: expected good or bad, got \"" +
                       escape_control(out->status[k]) + "\"");
  }
}

}  // namespace

FilRaw read_fil_raw(const std::string& bin, const std::string& precision) {
  const std::string root = root_of(bin);
  return parse_fil_raw(read_file(bin), read_file(root + "_channels.tsv"), read_file(root + "_meg.json"), root, precision);
}

FilRaw parse_fil_raw(const std::string& b, const std::string& channels_tsv, const std::string& meg_json,
                     const std::string& root, const std::string& precision) {
  const std::string bin = root + "_meg.bin";
  FilRaw out;
  std::vector<double> scale;
  parse_channels(channels_tsv, root + "_channels.tsv", &out, &scale);
  const Json meg = parse_json_text(meg_json, root + "_meg.json");
  const JsonCursor mc(meg, root + "_meg.json");
  out.sample_rate = mc.at("SamplingFrequency").number_in(0, 1e7, "Hz", true);
  if (mc.has("PowerLineFrequency") && mc.at("PowerLineFrequency").json().is_number())
    out.line_frequency = mc.at("PowerLineFrequency").number_in(0, 1e4, "Hz");
  if (precision != "single" && precision != "double") throw InputError("precision: expected single or double");
  const int bytes = precision == "single" ? 4 : 8;
  const size_t C = out.names.size();
  if (b.size() % (C * bytes) != 0)
    throw InputError(bin + ": " + std::to_string(b.size()) + " bytes is not a whole number of samples of " +
                     std::to_string(C) + " channels (" + precision + ")");
  out.samples = static_cast<long>(b.size() / (C * bytes));
  resize_large(&out.data, static_cast<size_t>(out.samples) * C);
  if (bytes == 4) decode_be_block<float>(b.data(), out.samples, C, scale.data(), out.data.data());
  else decode_be_block<double>(b.data(), out.samples, C, scale.data(), out.data.data());
  return out;
}

void write_fil_raw(const std::string& bin, const FilRaw& raw) {
  const std::string root = root_of(bin);
  const size_t C = raw.names.size();
  std::string b(raw.data.size() * 4, '\0');
  std::ostringstream ch;
  ch << "name\ttype\tunits\tstatus\n";
  std::vector<double> scale(C, 1.0);
  for (size_t c = 0; c < C; ++c) {
    const bool mag = c < raw.types.size() && (raw.types[c] == "MEGMAG" || raw.types[c] == "MEGREFMAG");
    scale[c] = mag ? 1e15 : 1.0;
    ch << raw.names[c] << '\t' << (c < raw.types.size() ? raw.types[c] : "MISC") << '\t' << (mag ? "fT" : "V") << '\t'
       << (c < raw.status.size() ? raw.status[c] : "good") << '\n';
  }
  for (size_t k = 0; k < raw.data.size(); ++k) {
    const float f = static_cast<float>(raw.data[k] * scale[k % C]);
    uint32_t w;
    std::memcpy(&w, &f, 4);
    for (int i = 0; i < 4; ++i) b[k * 4 + i] = static_cast<char>((w >> (24 - 8 * i)) & 0xff);
  }
  write_binary_file(bin, b);
  write_text_file(root + "_channels.tsv", ch.str());
  write_json_file(root + "_meg.json", Json{{"SamplingFrequency", raw.sample_rate},
                                           {"PowerLineFrequency", raw.line_frequency > 0 ? raw.line_frequency : 50.0},
                                           {"Manufacturer", "opmloc"}});
}

}  // namespace opmloc
