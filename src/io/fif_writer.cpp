#include "io/fif_writer.h"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <limits>

#include "io/fif_reader.h"
#include "io/file_guard.h"
#include "io/file_util.h"
#include "io/json_util.h"

namespace opmloc {

namespace {

enum : int {
  kDirPointer = 101, kDir = 102, kBlockStart = 104, kBlockEnd = 105, kMeasDate = 204, kComment = 206,
  kDataBuffer = 300, kDataSkip = 301, kBaseMin = 3568, kBaseMax = 3569, kDropLog = 3801,
};
enum : int { kMeasInfoBlock = 101, kAnnotBlock = 3810, kRawBlock = 102, kContinuousBlock = 112, kIasBlock = 119 };
enum : int { kTShort = 2, kTInt = 3, kTFloat = 4, kTDouble = 5, kTString = 10, kTPack16 = 16 };

struct Tag {
  int kind = 0, type = 0, size = 0, next = 0;
  size_t at = 0;  // header offset
  size_t data() const { return at + 16; }
};

uint32_t be32(const std::string& b, size_t at) {
  uint32_t v = 0;
  for (int k = 0; k < 4; ++k) v = (v << 8) | static_cast<unsigned char>(b[at + k]);
  return v;
}
int32_t i32(const std::string& b, size_t at) {
  const uint32_t u = be32(b, at);
  int32_t s;
  std::memcpy(&s, &u, 4);
  return s;
}
void put32(std::string* b, size_t at, uint32_t v) {
  for (int k = 3; k >= 0; --k, v >>= 8) (*b)[at + k] = static_cast<char>(v & 0xff);
}
void append32(std::string* b, uint32_t v) {
  b->append(4, '\0');
  put32(b, b->size() - 4, v);
}
void append64(std::string* b, uint64_t v) {
  for (int k = 7; k >= 0; --k) b->push_back(static_cast<char>((v >> (8 * k)) & 0xff));
}
uint32_t float_bits(float f) {
  uint32_t u;
  std::memcpy(&u, &f, 4);
  return u;
}
uint64_t double_bits(double d) {
  uint64_t u;
  std::memcpy(&u, &d, 8);
  return u;
}
void append_header(std::string* b, int kind, int type, int size, int next) {
  append32(b, static_cast<uint32_t>(kind));
  append32(b, static_cast<uint32_t>(type));
  append32(b, static_cast<uint32_t>(size));
  append32(b, static_cast<uint32_t>(next));
}

// Every tag in chain order (the reader's rules for `next`).
std::vector<Tag> chain(const std::string& b, const std::string& what) {
  std::vector<Tag> out;
  size_t pos = 0;
  while (pos < b.size()) {
    if (pos + 16 > b.size()) throw InputError(what + ": offset " + std::to_string(pos) + ": truncated tag header");
    Tag t{i32(b, pos), i32(b, pos + 4), i32(b, pos + 8), i32(b, pos + 12), pos};
    if (t.size < 0 || t.data() + static_cast<size_t>(t.size) > b.size())
      throw InputError(what + ": offset " + std::to_string(pos) + ": tag data beyond the end of the file");
    out.push_back(t);
    if (t.next > 0) {
      if (static_cast<size_t>(t.next) <= pos) throw InputError(what + ": offset " + std::to_string(pos) + ": bad next-tag pointer");
      pos = static_cast<size_t>(t.next);
    } else if (t.next == -1) {
      break;
    } else {
      pos = t.data() + static_cast<size_t>(t.size);
    }
  }
  return out;
}

int block_of(const std::string& b, const Tag& t) {
  return (t.kind == kBlockStart || t.kind == kBlockEnd) && t.type == kTInt && t.size >= 4 ? i32(b, t.data()) : -1;
}

// What the file already says about annotations and its time 0.
struct Existing {
  bool block = false, block_date = false;
  std::string date_tag;                // the block's FIFF_MEAS_DATE tag, whole
  std::vector<uint32_t> onset, max;    // float bits
  std::string description;             // ':'-separated, as stored
  Json ch_names = Json::array();
  bool has_ch_names = false;
  bool meas_date = false;
  int32_t date_s = 0, date_us = 0;
};

void read_existing_block(const std::string& b, const std::vector<Tag>& tags, size_t i, Existing* e) {
  e->block = true;
  for (int depth = 0; i < tags.size(); ++i) {
    const Tag& t = tags[i];
    if (t.kind == kBlockStart) ++depth;
    if (t.kind == kBlockEnd && --depth == 0) return;
    if (depth != 1) continue;
    if ((t.kind == kBaseMin || t.kind == kBaseMax) && t.type == kTFloat)
      for (int k = 0; k + 4 <= t.size; k += 4) (t.kind == kBaseMin ? e->onset : e->max).push_back(be32(b, t.data() + k));
    if (t.kind == kComment && t.type == kTString) e->description = b.substr(t.data(), t.size);
    if (t.kind == kMeasDate) {
      e->block_date = true;
      e->date_tag = b.substr(t.at, 16 + static_cast<size_t>(t.size));
    }
    if (t.kind == kDropLog && t.type == kTString) {
      try {
        e->ch_names = Json::parse(b.substr(t.data(), t.size));
        e->has_ch_names = e->ch_names.is_array();
      } catch (const std::exception&) {
        e->has_ch_names = false;
      }
    }
  }
}

Existing existing_of(const std::string& b, const std::vector<Tag>& tags) {
  Existing e;
  std::vector<int> blocks;
  for (size_t i = 0; i < tags.size(); ++i) {
    const Tag& t = tags[i];
    if (t.kind == kBlockStart) {
      if (block_of(b, t) == kAnnotBlock && !e.block) read_existing_block(b, tags, i, &e);
      blocks.push_back(block_of(b, t));
    } else if (t.kind == kBlockEnd) {
      if (!blocks.empty()) blocks.pop_back();
    } else if (t.kind == kMeasDate && !blocks.empty() && blocks.back() == kMeasInfoBlock && t.type == kTInt && t.size >= 8 &&
               !e.meas_date) {
      e.meas_date = true;
      e.date_s = i32(b, t.data());
      e.date_us = i32(b, t.data() + 4);
    }
  }
  return e;
}

std::string escaped(const std::string& s) {
  std::string out;
  for (char c : s) out += c == ':' ? std::string("{COLON}") : std::string(1, c);
  return out;
}

// The merged FIFFB_MNE_ANNOTATIONS block.
std::string annotation_block(const Existing& e, const std::vector<FifAnnotation>& mine, double offset) {
  std::string b;
  append_header(&b, kBlockStart, kTInt, 4, 0);
  append32(&b, kAnnotBlock);
  std::vector<uint32_t> onset = e.onset, max = e.max;
  std::vector<std::string> parts;
  if (!e.description.empty()) parts.push_back(e.description);
  Json names = e.has_ch_names ? e.ch_names : Json::array();
  if (!e.has_ch_names)
    for (size_t k = 0; k < e.onset.size(); ++k) names.push_back(Json::array());
  for (const auto& a : mine) {
    onset.push_back(float_bits(static_cast<float>(a.onset + offset)));
    max.push_back(float_bits(static_cast<float>(a.onset + offset + a.duration)));
    parts.push_back(escaped(a.description));
    names.push_back(a.channels);
  }
  for (const auto& [kind, v] : {std::pair{kBaseMin, &onset}, std::pair{kBaseMax, &max}}) {
    append_header(&b, kind, kTFloat, static_cast<int>(4 * v->size()), 0);
    for (uint32_t u : *v) append32(&b, u);
  }
  std::string desc;
  for (size_t k = 0; k < parts.size(); ++k) desc += (k ? ":" : "") + parts[k];
  append_header(&b, kComment, kTString, static_cast<int>(desc.size()), 0);
  b += desc;
  if (e.block_date) {
    std::string d = e.date_tag;
    put32(&d, 12, 0);
    b += d;
  } else if (!e.block && e.meas_date) {
    append_header(&b, kMeasDate, kTDouble, 16, 0);
    append64(&b, double_bits(e.date_s));
    append64(&b, double_bits(e.date_us));
  }
  const std::string js = names.dump();
  append_header(&b, kDropLog, kTString, static_cast<int>(js.size()), 0);
  b += js;
  append_header(&b, kBlockEnd, kTInt, 4, 0);
  append32(&b, kAnnotBlock);
  return b;
}

// One sample written in the buffer's storage type at out[at].
void put_sample(std::string* out, size_t at, int type, double raw) {
  switch (type) {
    case kTFloat: put32(out, at, float_bits(static_cast<float>(raw))); break;
    case kTDouble: {
      const uint64_t u = double_bits(raw);
      for (int k = 0; k < 8; ++k) (*out)[at + k] = static_cast<char>((u >> (8 * (7 - k))) & 0xff);
      break;
    }
    case kTInt: {
      const double r = std::clamp(std::round(raw), -2147483648.0, 2147483647.0);
      put32(out, at, static_cast<uint32_t>(static_cast<int32_t>(r)));
      break;
    }
    default: {
      const auto s = static_cast<uint16_t>(static_cast<int16_t>(std::clamp(std::round(raw), -32768.0, 32767.0)));
      (*out)[at] = static_cast<char>(s >> 8);
      (*out)[at + 1] = static_cast<char>(s & 0xff);
    }
  }
}

}  // namespace

namespace {

struct RewriteState {
  const FifRaw& raw;
  const std::vector<double>& data;
  const std::vector<char>& replace;
  std::vector<double> inv_cal;
  long n = 0, pending_skip = 0;
  bool any = false;
};

// The replaced channels' changed samples of one data buffer, patched in the output copy.
void patch_buffer(RewriteState* st, const Tag& t, std::string* out, size_t out_data) {
  const size_t C = st->raw.channels.size();
  const int bytes = fif_sample_bytes(t.type);
  if (bytes == 0) return;
  const long ns = t.size / (bytes * static_cast<long>(C));
  if (st->any) st->n += st->pending_skip * ns;
  st->pending_skip = 0;
  st->any = true;
  for (long s = 0; s < ns && st->n + s < st->raw.samples; ++s)
    for (size_t c = 0; c < C; ++c) {
      if (!st->replace[c]) continue;
      const size_t i = static_cast<size_t>(st->n + s) * C + c;
      const double v = st->data[i];
      if (v == st->raw.data[i] || !std::isfinite(v)) continue;
      put_sample(out, out_data + (s * C + c) * bytes, t.type, v * st->inv_cal[c]);
    }
  st->n += ns;
}

}  // namespace

std::string rewrite_fif_raw(const std::string& bytes, const std::string& what, const std::vector<double>& data,
                            const std::vector<char>& replace, const std::vector<FifAnnotation>& annotations) {
  return rewrite_fif_raw(bytes, parse_fif_raw(bytes, what), what, data, replace, annotations);
}

std::string rewrite_fif_raw(const std::string& bytes, const FifRaw& raw, const std::string& what,
                            const std::vector<double>& data, const std::vector<char>& replace,
                            const std::vector<FifAnnotation>& annotations) {
  const size_t C = raw.channels.size();
  if (data.size() != static_cast<size_t>(raw.samples) * C || replace.size() != C)
    throw InputError(what + ": the cleaned samples do not match the file's " + std::to_string(raw.samples) + " x " +
                     std::to_string(C));
  const std::vector<Tag> tags = chain(bytes, what);
  const Existing ex = existing_of(bytes, tags);
  RewriteState st{raw, data, replace, std::vector<double>(C, 0.0)};
  for (size_t c = 0; c < C; ++c) {
    const double k = static_cast<double>(raw.channels[c].range) * static_cast<double>(raw.channels[c].cal);
    if (replace[c] && !(k != 0 && std::isfinite(k))) throw InputError(what + ": channel " + raw.channels[c].name + ": zero calibration");
    st.inv_cal[c] = k != 0 ? 1.0 / k : 0.0;
  }
  // Onsets from the measurement's time 0 (MNE's convention), unless an older block holds
  // them relative to the first sample (no date in it while the file has one).
  const bool relative = ex.block && !ex.block_date && ex.meas_date;
  const double offset = relative ? 0.0 : raw.first_sample / raw.sample_rate;
  std::string out;
  out.reserve(bytes.size() + 4096);
  bool written = annotations.empty() && !ex.block, in_raw = false, raw_done = false;
  int skip_depth = 0, raw_depth = 0;
  size_t last_at = 0;
  for (const Tag& t : tags) {
    const int blk = block_of(bytes, t);
    if (skip_depth > 0 || (t.kind == kBlockStart && blk == kAnnotBlock)) {  // the old block: merged
      skip_depth += t.kind == kBlockStart ? 1 : t.kind == kBlockEnd ? -1 : 0;
      continue;
    }
    if (t.kind == kDir) continue;
    const bool raw_start = t.kind == kBlockStart && (blk == kRawBlock || blk == kContinuousBlock || blk == kIasBlock);
    if (raw_start && !written) {
      out += annotation_block(ex, annotations, offset);
      written = true;
    }
    if (raw_start && !in_raw && !raw_done) in_raw = true;
    if (in_raw) raw_depth += t.kind == kBlockStart ? 1 : t.kind == kBlockEnd ? -1 : 0;
    const size_t at = last_at = out.size();
    out.append(bytes, t.at, 16 + static_cast<size_t>(t.size));
    put32(&out, at + 12, 0);
    if (t.kind == kDirPointer && t.size >= 4) put32(&out, at + 16, static_cast<uint32_t>(-1));
    if (in_raw && raw_depth == 1 && t.kind == kDataSkip && t.type == kTInt && t.size >= 4) st.pending_skip += i32(bytes, t.data());
    if (in_raw && raw_depth == 1 && t.kind == kDataBuffer) patch_buffer(&st, t, &out, at + 16);
    if (in_raw && raw_depth == 0) in_raw = false, raw_done = true;
  }
  if (!written) throw InputError(what + ": no raw data block to put the annotations before");
  if (!tags.empty() && tags.back().next == -1) put32(&out, last_at + 12, static_cast<uint32_t>(-1));
  return out;
}

}  // namespace opmloc

namespace opmloc {

namespace {

enum : int {
  kFileId = 100, kMeasBlock = 100, kNchan = 200, kSfreq = 201, kChInfo = 203, kFirstSample = 208, kLineFreq = 235,
  kNop = 108, kBadChannelsBlock = 359, kChNameList = 3507, kChInfoBlock = 113, kDacqName = 258,
};
enum : int { kTChInfo = 30, kTIdStruct = 31 };
constexpr int kStructName = 15;  // characters of a name in the channel info struct

void append_tag(std::string* b, int kind, int type, const std::string& payload) {
  append_header(b, kind, type, static_cast<int>(payload.size()), 0);
  *b += payload;
}
std::string int_payload(std::initializer_list<int32_t> v) {
  std::string p;
  for (int32_t x : v) append32(&p, static_cast<uint32_t>(x));
  return p;
}
std::string float_payload(double v) {
  std::string p;
  append32(&p, float_bits(static_cast<float>(v)));
  return p;
}
void block(std::string* b, int kind, int which) { append_tag(b, kind, kTInt, int_payload({which})); }

// fiffChInfoRec: scan no, log no, kind, range, cal, coil type, loc[12], unit, unit mul, name[16].
std::string channel_struct(const FifChannel& c, int k) {
  std::string p = int_payload({k + 1, k + 1, c.kind});
  append32(&p, float_bits(c.range));
  append32(&p, float_bits(c.cal));
  append32(&p, static_cast<uint32_t>(c.coil_type));
  for (float v : c.loc) append32(&p, float_bits(v));
  append32(&p, static_cast<uint32_t>(c.unit));
  append32(&p, 0);
  std::string name = c.name.substr(0, kStructName);
  name.resize(16, '\0');
  return p + name;
}

void check_new(const NewFifRaw& r, const std::string& what) {
  if (!(r.sample_rate > 0 && r.sample_rate <= 1e7)) throw InputError(what + ": sample rate: expected 0 to 1e7 Hz");
  if (r.channels.empty()) throw InputError(what + ": no channels to write");
  if (!r.data || r.samples < 0 || r.data->size() != static_cast<size_t>(r.samples) * r.channels.size())
    throw InputError(what + ": the samples do not match " + std::to_string(r.samples) + " x " +
                     std::to_string(r.channels.size()));
  for (const FifChannel& c : r.channels) {
    const std::string why = name_problem(c.name);
    if (!why.empty() || c.name.find(':') != std::string::npos)
      throw InputError(what + ": channel \"" + c.name + "\": " + (why.empty() ? "':' cannot be written in a FIF name list" : why));
    const double k = static_cast<double>(c.range) * static_cast<double>(c.cal);
    if (!(k != 0 && std::isfinite(k))) throw InputError(what + ": channel " + c.name + ": zero calibration");
  }
}

void append_meas_info(std::string* b, const NewFifRaw& r) {
  block(b, kBlockStart, kMeasInfoBlock);
  append_tag(b, kNchan, kTInt, int_payload({static_cast<int32_t>(r.channels.size())}));
  append_tag(b, kSfreq, kTFloat, float_payload(r.sample_rate));
  if (r.line_frequency > 0) append_tag(b, kLineFreq, kTFloat, float_payload(r.line_frequency));
  for (size_t k = 0; k < r.channels.size(); ++k) append_tag(b, kChInfo, kTChInfo, channel_struct(r.channels[k], static_cast<int>(k)));
  if (!r.bads.empty()) {
    std::string list;
    for (const auto& n : r.bads) list += (list.empty() ? "" : ":") + n;
    block(b, kBlockStart, kBadChannelsBlock);
    append_tag(b, kChNameList, kTString, list);
    block(b, kBlockEnd, kBadChannelsBlock);
  }
  const bool long_names = std::any_of(r.channels.begin(), r.channels.end(),
                                      [](const FifChannel& c) { return c.name.size() > kStructName; });
  for (size_t k = 0; long_names && k < r.channels.size(); ++k) {
    block(b, kBlockStart, kChInfoBlock);
    append_tag(b, kDacqName, kTString, r.channels[k].name);
    block(b, kBlockEnd, kChInfoBlock);
  }
  block(b, kBlockEnd, kMeasInfoBlock);
}

void append_raw_data(std::string* b, const NewFifRaw& r) {
  const size_t C = r.channels.size();
  std::vector<double> inv(C);
  for (size_t c = 0; c < C; ++c) inv[c] = 1.0 / (static_cast<double>(r.channels[c].range) * static_cast<double>(r.channels[c].cal));
  block(b, kBlockStart, kRawBlock);
  append_tag(b, kFirstSample, kTInt, int_payload({0}));
  const long per = std::max(1L, std::min(static_cast<long>(std::ceil(r.sample_rate)), static_cast<long>(1 << 24) / static_cast<long>(C)));
  for (long s0 = 0; s0 < r.samples; s0 += per) {
    const long ns = std::min(per, r.samples - s0);
    append_header(b, kDataBuffer, kTFloat, static_cast<int>(4 * ns * C), 0);
    const size_t at = b->size();
    b->resize(at + 4 * static_cast<size_t>(ns) * C);
    for (long s = 0; s < ns; ++s)
      for (size_t c = 0; c < C; ++c)
        put32(b, at + 4 * (static_cast<size_t>(s) * C + c),
              float_bits(static_cast<float>((*r.data)[static_cast<size_t>(s0 + s) * C + c] * inv[c])));
  }
  block(b, kBlockEnd, kRawBlock);
}

}  // namespace

std::string new_fif_raw(const NewFifRaw& r, const std::vector<FifAnnotation>& annotations, const std::string& what) {
  check_new(r, what);
  std::string b;
  b.reserve(4 * r.data->size() + 4096 + 120 * r.channels.size());
  append_tag(&b, kFileId, kTIdStruct, int_payload({(1 << 16) | 3, 0, 0, 0, 0}));  // FIFFC_VERSION 1.3, no machine, no time
  append_tag(&b, kDirPointer, kTInt, int_payload({-1}));
  block(&b, kBlockStart, kMeasBlock);
  append_meas_info(&b, r);
  if (!annotations.empty()) b += annotation_block(Existing{}, annotations, 0.0);
  append_raw_data(&b, r);
  block(&b, kBlockEnd, kMeasBlock);
  append_header(&b, kNop, kTInt, 0, -1);  // FIFFV_NEXT_NONE: the last tag
  return b;
}

}  // namespace opmloc
