#include "io/fif_reader.h"

#include <cmath>
#include <cstdint>
#include <cstring>
#include <limits>
#include <set>

#include "io/big_endian.h"
#include "io/file_guard.h"
#include "io/file_util.h"
#include "io/json_util.h"

namespace opmloc {

namespace {

enum : int {
  kBlockStart = 104, kBlockEnd = 105, kMeasInfo = 101, kRawData = 102, kContinuousData = 112, kIasRawData = 119,
  kNchan = 200, kSfreq = 201, kChInfo = 203, kFirstSample = 208, kDataBuffer = 300, kDataSkip = 301,
  kChInfoBlock = 113, kChDacqName = 258,
};
enum : int { kTShort = 2, kTInt = 3, kTFloat = 4, kTDouble = 5, kTString = 10, kTChInfo = 30, kTPack16 = 16 };
constexpr long kMaxValues = 2'000'000'000L / 8;  // 2 GB of doubles

struct Tag {
  int kind = 0, type = 0, size = 0, next = 0;
  size_t data = 0;  // offset of the data in the file
};

class Reader {
 public:
  Reader(const std::string& bytes, const std::string& what) : b_(bytes), what_(what) {}
  [[noreturn]] void fail(size_t at, const std::string& why) const {
    throw InputError(what_ + ": offset " + std::to_string(at) + ": " + why);
  }
  bool done() const { return pos_ >= b_.size(); }
  const std::string& bytes() const { return b_; }
  Tag next_tag() {
    if (pos_ + 16 > b_.size()) fail(pos_, "truncated tag header");
    Tag t;
    t.kind = i32(pos_);
    t.type = i32(pos_ + 4);
    t.size = i32(pos_ + 8);
    t.next = i32(pos_ + 12);
    t.data = pos_ + 16;
    if (t.size < 0 || t.data + static_cast<size_t>(t.size) > b_.size()) fail(pos_, "tag data beyond the end of the file");
    if (t.next > 0) {
      if (static_cast<size_t>(t.next) <= pos_ || static_cast<size_t>(t.next) > b_.size()) fail(pos_, "bad next-tag pointer");
      pos_ = static_cast<size_t>(t.next);
    } else if (t.next == -1) {
      pos_ = b_.size();  // FIFFV_NEXT_NONE: the last tag
    } else {
      pos_ = t.data + static_cast<size_t>(t.size);
    }
    return t;
  }
  int32_t i32(size_t at) const {
    uint32_t v = 0;
    for (int k = 0; k < 4; ++k) v = (v << 8) | static_cast<unsigned char>(b_[at + k]);
    int32_t s;
    std::memcpy(&s, &v, 4);
    return s;
  }
  int16_t i16(size_t at) const {
    const uint16_t v = static_cast<uint16_t>((static_cast<unsigned char>(b_[at]) << 8) | static_cast<unsigned char>(b_[at + 1]));
    int16_t s;
    std::memcpy(&s, &v, 2);
    return s;
  }
  float f32(size_t at) const {
    const int32_t v = i32(at);
    float f;
    std::memcpy(&f, &v, 4);
    return f;
  }
  double f64(size_t at) const {
    uint64_t v = 0;
    for (int k = 0; k < 8; ++k) v = (v << 8) | static_cast<unsigned char>(b_[at + k]);
    double d;
    std::memcpy(&d, &v, 8);
    return d;
  }
  int scalar_int(const Tag& t) const {
    if (t.type != kTInt || t.size < 4) fail(t.data - 16, "expected an int");
    return i32(t.data);
  }
  std::string text(const Tag& t) const { return b_.substr(t.data, static_cast<size_t>(t.size)); }

 private:
  const std::string& b_;
  std::string what_;
  size_t pos_ = 0;
};

FifChannel channel_info(const Reader& r, const Tag& t) {
  if (t.type != kTChInfo || t.size < 96) r.fail(t.data - 16, "FIFF_CH_INFO: expected a 96-byte channel info struct");
  FifChannel c;
  const size_t d = t.data;
  c.kind = r.i32(d + 8);
  c.range = r.f32(d + 12);
  c.cal = r.f32(d + 16);
  c.coil_type = r.i32(d + 20);
  for (int k = 0; k < 12; ++k) c.loc[k] = r.f32(d + 24 + 4 * k);
  c.unit = r.i32(d + 72);
  std::string name = r.text(Tag{0, 0, 16, 0, d + 80});
  c.name = name.substr(0, name.find('\0'));
  return c;
}

const char* format_of(int type) {
  return type == kTDouble ? "double" : type == kTFloat ? "single" : type == kTInt ? "int" : "short";
}

struct Buffers {
  std::vector<Tag> tags;          // data buffers in order
  std::vector<long> skip_before;  // buffers of zeros before each
  long first_sample = 0;
  long initial_skip = 0;
};

void decode_buffer(const std::string& b, int type, size_t at, long ns, size_t nch, const double* cal, double* out) {
  const char* src = b.data() + at;
  switch (type) {
    case kTShort: case kTPack16: decode_be_block<int16_t>(src, ns, nch, cal, out); break;
    case kTInt: decode_be_block<int32_t>(src, ns, nch, cal, out); break;
    case kTFloat: decode_be_block<float>(src, ns, nch, cal, out); break;
    default: decode_be_block<double>(src, ns, nch, cal, out); break;
  }
}

void fill_samples(const Reader& r, const Buffers& B, FifRaw* out) {
  const size_t nch = out->channels.size();
  std::vector<double> cal(nch);
  for (size_t c = 0; c < nch; ++c) cal[c] = static_cast<double>(out->channels[c].range) * static_cast<double>(out->channels[c].cal);
  long total = 0, skipped = 0;
  for (size_t k = 0; k < B.tags.size(); ++k) {
    const long ns = B.tags[k].size / (fif_sample_bytes(B.tags[k].type) * static_cast<long>(nch));
    total += ns * (1 + B.skip_before[k]);
    skipped += ns * B.skip_before[k];
    if (total * static_cast<long>(nch) > kMaxValues) r.fail(B.tags[k].data, "more samples than opmloc reads at once");
  }
  // A gap is filled (flagged dead) to keep the time axis; one far longer than the data
  // it separates is no recording's pause (a 20-byte tag must not cost gigabytes). The
  // allowance counts values (samples x channels, 32 MB of doubles): a 1e6-sample gap in
  // a 300-channel file of a few kilobytes would otherwise fill 2.4 GB.
  constexpr long kMaxGapFactor = 10, kMinGapAllowance = 4'000'000;
  if (skipped * static_cast<long>(nch) > kMinGapAllowance && skipped > kMaxGapFactor * (total - skipped))
    r.fail(0, "FIFF_DATA_SKIP: gaps of " + std::to_string(skipped) + " samples around " +
                  std::to_string(total - skipped) + " recorded ones; refusing to fill them");
  if (total == 0) r.fail(0, "FIFF_DATA_BUFFER: the raw data hold no samples");
  resize_large(&out->data, static_cast<size_t>(total) * nch);
  long n = 0;
  for (size_t k = 0; k < B.tags.size(); ++k) {
    const Tag& t = B.tags[k];
    const int bytes = fif_sample_bytes(t.type);
    const long ns = t.size / (bytes * static_cast<long>(nch));
    if (B.skip_before[k] > 0) {
      out->skips.emplace_back(n, n + B.skip_before[k] * ns);
      n += B.skip_before[k] * ns;
    }
    if (ns == 0) continue;  // an empty buffer (and no data at all: no element to point at)
    decode_buffer(r.bytes(), t.type, t.data, ns, nch, cal.data(), out->data.data() + static_cast<size_t>(n) * nch);
    n += ns;
  }
  out->samples = total;
}

// The raw-data block's children, up to its end.
void read_raw_block(Reader& r, Buffers* B, size_t nch) {
  long pending_skip = 0;
  bool any = false;
  for (int depth = 1; depth > 0 && !r.done();) {
    const Tag t = r.next_tag();
    if (t.kind == kBlockStart) ++depth;
    if (t.kind == kBlockEnd) --depth;
    if (depth != 1) continue;
    if (t.kind == kFirstSample) B->first_sample = r.scalar_int(t);
    if (t.kind == kDataSkip) {
      const int k = r.scalar_int(t);
      if (k < 0 || k > 1000000) r.fail(t.data, "FIFF_DATA_SKIP: bad count");
      (any ? pending_skip : B->initial_skip) += k;
    }
    if (t.kind != kDataBuffer) continue;
    const int bytes = fif_sample_bytes(t.type);
    if (bytes == 0) r.fail(t.data - 16, "FIFF_DATA_BUFFER: unsupported sample type " + std::to_string(t.type));
    if (nch == 0 || t.size % (bytes * static_cast<long>(nch)) != 0)
      r.fail(t.data - 16, "FIFF_DATA_BUFFER: size is not a whole number of samples of " + std::to_string(nch) + " channels");
    if (!B->tags.empty() && B->tags.front().type != t.type) r.fail(t.data - 16, "FIFF_DATA_BUFFER: mixed sample types");
    B->tags.push_back(t);
    B->skip_before.push_back(pending_skip);
    pending_skip = 0;
    any = true;
  }
}

// The info's direct children, and the full channel names of its FIFFB_CH_INFO blocks
// (MNE's new-style channel info, written when names exceed 15 characters).
void read_meas_info(Reader& r, FifRaw* out, std::vector<std::string>* full_names) {
  std::vector<int> blocks{kMeasInfo};
  while (!blocks.empty() && !r.done()) {
    const Tag t = r.next_tag();
    if (t.kind == kBlockStart) {
      blocks.push_back(r.scalar_int(t));
      if (blocks.size() == 2 && blocks.back() == kChInfoBlock) full_names->emplace_back();
      continue;
    }
    if (t.kind == kBlockEnd) {
      blocks.pop_back();
      continue;
    }
    if (blocks.size() == 2 && blocks.back() == kChInfoBlock && t.kind == kChDacqName && t.type == kTString)
      full_names->back() = r.text(t);
    if (blocks.size() != 1) continue;
    if (t.kind == kSfreq) {
      if (t.type != kTFloat || t.size < 4) r.fail(t.data, "FIFF_SFREQ: expected a float");
      out->sample_rate = r.f32(t.data);
    }
    if (t.kind == kChInfo) out->channels.push_back(channel_info(r, t));
  }
}

// Names are how the layout picks channels: unique, printable, non-empty (a second
// "STI101" would otherwise hide behind the first).
void check_channel_names(const Reader& r, const std::vector<FifChannel>& channels) {
  std::set<std::string> seen;
  for (size_t k = 0; k < channels.size(); ++k) {
    const std::string why = name_problem(channels[k].name);
    if (!why.empty()) r.fail(0, "channel " + std::to_string(k) + ": " + why);
    if (!seen.insert(channels[k].name).second)
      r.fail(0, "channel " + std::to_string(k) + ": name \"" + channels[k].name + "\" is not unique");
  }
}

}  // namespace

int fif_sample_bytes(int type) {
  switch (type) {
    case kTShort: case kTPack16: return 2;
    case kTInt: case kTFloat: return 4;
    case kTDouble: return 8;
    default: return 0;
  }
}

FifRaw parse_fif_raw(const std::string& bytes, const std::string& what) {
  Reader r(bytes, what);
  FifRaw out;
  Buffers B;
  std::vector<std::string> full_names;
  bool info_read = false, raw_read = false;
  const Tag first = r.next_tag();
  if (first.kind != 100) r.fail(0, "not a FIF file (no FIFF_FILE_ID first)");
  while (!r.done()) {
    const Tag t = r.next_tag();
    if (t.kind != kBlockStart) continue;
    const int block = r.scalar_int(t);
    if (block == kMeasInfo && !info_read) {
      read_meas_info(r, &out, &full_names);
      info_read = true;
    } else if ((block == kRawData || block == kContinuousData || block == kIasRawData) && !raw_read) {
      read_raw_block(r, &B, out.channels.size());
      raw_read = true;
    }
  }
  if (!info_read || out.channels.empty()) r.fail(0, "no measurement info with channels");
  if (!raw_read || B.tags.empty()) r.fail(0, "no raw data buffers (an evoked or epochs file?)");
  if (!(out.sample_rate > 0) || !(out.sample_rate <= 1e7)) r.fail(0, "FIFF_SFREQ: missing, not positive or beyond 10 MHz");
  if (full_names.size() == out.channels.size())
    for (size_t k = 0; k < full_names.size(); ++k)
      if (!full_names[k].empty()) out.channels[k].name = full_names[k];
  check_channel_names(r, out.channels);
  out.format = format_of(B.tags.front().type);
  fill_samples(r, B, &out);
  out.first_sample = B.first_sample;
  return out;
}

FifRaw read_fif_raw(const std::string& path) { return parse_fif_raw(read_file(path), path); }

}  // namespace opmloc
