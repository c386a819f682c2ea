#include "io/couplings_bin.h"

#include <atomic>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <unordered_map>

#include "io/couplings_fast.h"
#include "io/couplings_rules.h"
#include "io/file_guard.h"
#include "io/file_util.h"
#include "math/stage_timer.h"

namespace opmloc {

using namespace couplings_rules;

namespace {
constexpr char kMagic[8] = {'O', 'P', 'M', 'L', 'C', 'B', 'I', 'N'};
constexpr uint32_t kBinVersion = 1;
constexpr uint32_t kHeaderBytes = 48;
constexpr uint32_t kMaxDimension = 1u << 16;  // rows or columns of one block
enum Flag : uint32_t { kQuadrature = 1, kFrequency = 2, kSigma = 4, kCovariance = 8 };

uint64_t hash_of(std::string_view s) { return content_hash64(s.data(), s.size()); }

// ----------------------------------------------------------------- writing
class Out {
 public:
  explicit Out(std::string* s) : s_(s) {}
  void u32(uint32_t v) { put(&v, 4); }
  void u64(uint64_t v) { put(&v, 8); }
  void f64(double v) { put(&v, 8); }
  void text(std::string_view t) {
    u64(t.size());
    s_->append(t.data(), t.size());
  }
  void matrix(const Eigen::MatrixXd& M) {  // row-major, as the JSON's rows
    u32(static_cast<uint32_t>(M.rows()));
    u32(static_cast<uint32_t>(M.cols()));
    for (int r = 0; r < M.rows(); ++r)
      for (int c = 0; c < M.cols(); ++c) f64(M(r, c));
  }

 private:
  void put(const void* p, size_t n) { s_->append(static_cast<const char*>(p), n); }
  std::string* s_;
};

// What the JSON entry of m holds (couplings_text), block for block: the reader rebuilds
// the Measurement from these as parse_couplings does from the text.
void put_measurement(Out* o, const Measurement& m, uint32_t source, uint32_t receiver) {
  uint32_t flags = 0;
  if (m.quadrature.size() > 0) flags |= kQuadrature;
  if (!m.frequency.empty()) flags |= kFrequency;
  if (m.covariance.size() > 0) flags |= m.diagonal ? kSigma : kCovariance;
  o->u32(flags);
  o->u32(source);
  o->u32(receiver);
  o->matrix(m.coupling);
  if (flags & kQuadrature) o->matrix(m.quadrature);
  if (flags & kFrequency) {
    o->u64(m.frequency.size());
    for (double f : m.frequency) o->f64(f);
  }
  if (flags & kCovariance) o->matrix(m.covariance);
  if (flags & kSigma) o->matrix(sigma_of(m));  // the file's sigma: the reader squares it as the parser does
}

std::string payload_of(const CouplingSet& set) {
  std::string s;
  s.reserve(set.measurements.size() * 512 + 4096);
  Out o(&s);
  std::unordered_map<std::string, uint32_t> index;
  std::vector<const std::string*> ids;
  const auto id = [&](const std::string& x) {
    const auto [it, fresh] = index.emplace(x, static_cast<uint32_t>(ids.size()));
    if (fresh) ids.push_back(&it->first);
    return it->second;
  };
  std::vector<std::pair<uint32_t, uint32_t>> ends;
  ends.reserve(set.measurements.size());
  for (const auto& m : set.measurements) ends.emplace_back(id(m.source), id(m.receiver));
  o.u64(ids.size());
  for (const std::string* x : ids) o.text(*x);
  o.u64(set.measurements.size());
  for (size_t i = 0; i < set.measurements.size(); ++i)
    put_measurement(&o, set.measurements[i], ends[i].first, ends[i].second);
  // As the JSON holds them (written only when not empty): the reader parses this text.
  o.text(set.receivers.empty() ? "" : receivers_to_json(set.receivers).dump());
  o.text(set.diagnostics.empty() ? "" : diagnostics_to_json(set.diagnostics).dump());
  return s;
}

// ----------------------------------------------------------------- reading
struct Unusable {};  // the companion is not this JSON's or not whole: parse the JSON

// Every read checks its length against what is left first: a truncated or garbage
// companion ends in Unusable, never beyond the buffer.
class In {
 public:
  In(const char* p, size_t n) : p_(p), left_(n) {}
  size_t left() const { return left_; }
  uint32_t u32() { return take<uint32_t>(); }
  uint64_t u64() { return take<uint64_t>(); }
  double f64() { return take<double>(); }
  std::string_view bytes(uint64_t n) {
    need(n);
    const std::string_view v(p_, static_cast<size_t>(n));
    p_ += n;
    left_ -= static_cast<size_t>(n);
    return v;
  }
  std::string_view text() { return bytes(u64()); }
  /// A count of items of at least `min_bytes` each, which the rest must be able to hold.
  uint64_t count(size_t min_bytes) {
    const uint64_t n = u64();
    if (n > left_ / min_bytes) throw Unusable();
    return n;
  }
  Eigen::MatrixXd matrix() {
    const uint64_t rows = u32(), cols = u32();
    if (rows > kMaxDimension || cols > kMaxDimension || rows * cols > left_ / 8) throw Unusable();
    Eigen::MatrixXd M(static_cast<Eigen::Index>(rows), static_cast<Eigen::Index>(cols));
    for (Eigen::Index r = 0; r < M.rows(); ++r)
      for (Eigen::Index c = 0; c < M.cols(); ++c) M(r, c) = f64();
    return M;
  }

 private:
  void need(uint64_t n) const {
    if (n > left_) throw Unusable();
  }
  template <class T>
  T take() {
    need(sizeof(T));
    T v;
    std::memcpy(&v, p_, sizeof(T));
    p_ += sizeof(T);
    left_ -= sizeof(T);
    return v;
  }
  const char* p_;
  size_t left_;
};

void require(bool ok) {
  if (!ok) throw Unusable();
}

// A coupling or quadrature block: n x m of the pair, every entry within 0.01 T.
Eigen::MatrixXd read_block(In* in, int n, int mm) {
  Eigen::MatrixXd M = in->matrix();
  int r = 0, c = 0;
  require(M.rows() == n && M.cols() == mm && !first_unbounded(M, kMaxCoupling, &r, &c));
  return M;
}

void read_noise(In* in, uint32_t flags, Measurement* m, int n, int mm) {
  if (flags & kCovariance) {
    m->covariance = in->matrix();
    m->diagonal = false;
    require(m->covariance.rows() == n * mm && m->covariance.cols() == n * mm && m->covariance.allFinite() &&
            covariance_problem(m->covariance) == nullptr);
  } else if (flags & kSigma) {
    const Eigen::MatrixXd s = in->matrix();
    require(s.rows() == n && s.cols() == mm);
    for (int r = 0; r < n; ++r)
      for (int c = 0; c < mm; ++c) require(sigma_ok(s(r, c)));
    m->covariance = covariance_of_sigma(s);
    require(m->covariance.allFinite());
  }
}

// One measurement, through parse_couplings' rules in its order (couplings_rules.h).
Measurement read_measurement(In* in, const std::vector<std::string>& ids, const Layout& layout) {
  const uint32_t flags = in->u32(), source = in->u32(), receiver = in->u32();
  require(flags < 16 && !((flags & kSigma) && (flags & kCovariance)) && source < ids.size() && receiver < ids.size());
  Measurement m;
  m.source = ids[source];
  m.receiver = ids[receiver];
  bool source_bad = false;
  require(resolve_one(&m, layout, &source_bad).empty());
  const int n = layout.sensor(m.receiver_ref).model.n();
  const int mm = layout.element(m.source_ref).model.m();
  m.coupling = read_block(in, n, mm);
  if (flags & kQuadrature) m.quadrature = read_block(in, n, mm);
  if (flags & kFrequency) {
    require(in->u64() == static_cast<uint64_t>(mm));
    m.frequency.reserve(mm);
    for (int c = 0; c < mm; ++c) {
      m.frequency.push_back(in->f64());
      require(frequency_ok(m.frequency.back()));
    }
  }
  read_noise(in, flags, &m, n, mm);
  return m;
}

void check_header(std::string_view bin, std::string_view json_text) {
  require(bin.size() >= kHeaderBytes && std::memcmp(bin.data(), kMagic, sizeof kMagic) == 0);
  In h(bin.data() + sizeof kMagic, kHeaderBytes - sizeof kMagic);
  require(h.u32() == kBinVersion && h.u32() == kHeaderBytes);
  require(h.u64() == json_text.size() && h.u64() == hash_of(json_text));
  const std::string_view payload = bin.substr(kHeaderBytes);
  require(h.u64() == payload.size() && h.u64() == hash_of(payload));
}

// Whether a companion belongs beside this path: a regular file, not named through /dev or
// /proc (/dev/stdout redirected to a file stats as one, and /dev/stdout.bin is no place).
bool companion_place(const std::string& json_path) {
  namespace fs = std::filesystem;
  if (file_size(json_path) < 0) return false;
  std::error_code ec;
  const fs::path given = fs::absolute(json_path, ec).lexically_normal();
  const fs::path target = fs::canonical(json_path, ec);
  for (const std::string& s : {given.string(), target.string()})
    if (s.rfind("/dev/", 0) == 0 || s.rfind("/proc/", 0) == 0) return false;
  return true;
}

CouplingSet decode(std::string_view bin, std::string_view json_text, const Layout& layout) {
  check_header(bin, json_text);
  In in(bin.data() + kHeaderBytes, bin.size() - kHeaderBytes);
  std::vector<std::string> ids(in.count(8));
  for (auto& id : ids) id = std::string(in.text());
  CouplingSet set;
  const uint64_t k = in.count(12 + 8);
  require(k > 0);
  set.measurements.reserve(k);
  for (uint64_t i = 0; i < k; ++i) set.measurements.push_back(read_measurement(&in, ids, layout));
  // The same text the JSON holds, parsed by the same parser: the same values.
  if (const std::string_view t = in.text(); !t.empty()) {
    const Json j = parse_json_text(std::string(t), "companion");
    take_receivers(JsonCursor(j, "companion", "receivers"), &set);
  }
  if (const std::string_view t = in.text(); !t.empty()) {
    const Json j = parse_json_text(std::string(t), "companion");
    take_diagnostics(JsonCursor(j, "companion", "diagnostics"), &set);
  }
  require(in.left() == 0);
  return set;
}
}  // namespace

std::string couplings_bin_path(const std::string& json_path) { return json_path + ".bin"; }

bool couplings_bin_enabled() {
#if defined(__BYTE_ORDER__) && __BYTE_ORDER__ != __ORDER_LITTLE_ENDIAN__
  return false;  // the numbers are the host's bytes: little-endian only
#else
  const char* v = std::getenv("OPMLOC_NO_COUPLINGS_BIN");
  return v == nullptr || *v == '\0' || std::strcmp(v, "0") == 0;
#endif
}

std::string couplings_bin_header(std::string_view payload, std::string_view json_text) {
  std::string h(kMagic, sizeof kMagic);
  Out o(&h);
  o.u32(kBinVersion);
  o.u32(kHeaderBytes);
  o.u64(json_text.size());
  o.u64(hash_of(json_text));
  o.u64(payload.size());
  o.u64(hash_of(payload));
  return h;
}

std::string couplings_bin_bytes(const CouplingSet& set, std::string_view json_text) {
  const std::string payload = payload_of(set);
  return couplings_bin_header(payload, json_text) + payload;
}

std::optional<CouplingSet> couplings_from_bin(std::string_view bin, std::string_view json_text, const Layout& layout) {
  try {
    return decode(bin, json_text, layout);
  } catch (const Unusable&) {
  } catch (const std::exception&) {  // a receivers text that is not JSON, no memory, ...
  }
  return std::nullopt;
}

std::optional<CouplingSet> read_couplings_bin(const std::string& json_path, std::string_view json_text,
                                              const Layout& layout) {
  if (!couplings_bin_enabled() || !companion_place(json_path)) return std::nullopt;
  const std::string bin = couplings_bin_path(json_path);
  const long long size = file_size(bin);
  // A companion is smaller than twice its JSON (8 bytes a number against >= 4 characters):
  // anything far larger is not one, and is not read.
  if (size < static_cast<long long>(kHeaderBytes) || static_cast<unsigned long long>(size) > 4 * json_text.size() + 65536)
    return std::nullopt;
  try {
    StageTimer t("read couplings: companion");
    return couplings_from_bin(read_file_prefix(bin, static_cast<size_t>(size)), json_text, layout);
  } catch (const std::exception&) {  // unreadable: the JSON is there
    return std::nullopt;
  }
}

void write_couplings_bin(const std::string& json_path, const CouplingSet& set, std::string_view json_text) {
  if (!couplings_bin_enabled() || !companion_place(json_path)) return;
  try {
    write_binary_file(couplings_bin_path(json_path), couplings_bin_bytes(set, json_text));
  } catch (const std::exception& e) {
    static std::atomic<bool> warned{false};
    if (!warned.exchange(true))
      std::fprintf(stderr, "warning: %s; the couplings' binary companion was not written (readers parse the JSON "
                   "instead, slower)\n", e.what());
  }
}

}  // namespace opmloc
