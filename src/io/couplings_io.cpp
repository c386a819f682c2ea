#include "io/couplings_io.h"
#include "opmloc_version.h"

#include <Eigen/Cholesky>

#include "io/couplings_bin.h"
#include "io/couplings_check.h"
#include "io/couplings_rules.h"
#include "io/couplings_fast.h"
#include "io/file_guard.h"
#include "io/poses_io.h"
#include "io/file_util.h"
#include "math/stage_timer.h"

namespace opmloc {

namespace couplings_rules {

bool first_unbounded(const Eigen::MatrixXd& M, double bound, int* row, int* col) {
  for (int r = 0; r < M.rows(); ++r)
    for (int k = 0; k < M.cols(); ++k)
      if (!(std::abs(M(r, k)) <= bound)) {
        *row = r;
        *col = k;
        return true;
      }
  return false;
}

const char* covariance_problem(const Eigen::MatrixXd& C) {
  const double asym = (C - C.transpose()).cwiseAbs().maxCoeff();
  if (asym > kSymmetryTolerance * C.cwiseAbs().maxCoeff()) return "not symmetric";
  Eigen::LLT<Eigen::MatrixXd> llt(C);
  if (llt.info() != Eigen::Success) return "not positive definite";
  if (!(C.diagonal().maxCoeff() <= kMaxCoupling * kMaxCoupling)) return "variances beyond (0.01 T)^2";
  if (!(C.diagonal().minCoeff() >= kMinSigma * kMinSigma)) return "variances below (1e-24 T)^2";
  return nullptr;
}

Eigen::MatrixXd covariance_of_sigma(const Eigen::MatrixXd& sigma) {
  const Eigen::Index n = sigma.rows(), m = sigma.cols();
  Eigen::MatrixXd C = Eigen::MatrixXd::Zero(n * m, n * m);
  for (Eigen::Index r = 0; r < n; ++r)
    for (Eigen::Index c = 0; c < m; ++c) C(r * m + c, r * m + c) = sigma(r, c) * sigma(r, c);  // row-major order
  return C;
}

void take_receivers(const JsonCursor& c, CouplingSet* set) { set->receivers = receivers_from_cursor(c); }

void take_diagnostics(const JsonCursor& c, CouplingSet* set) {
  const size_t n = c.array_size();
  set->diagnostics.clear();
  for (size_t k = 0; k < n; ++k)
    set->diagnostics.push_back(diagnostic_from_json(c.at(k).json(), c.file() + ": diagnostics[" + std::to_string(k) + "]"));
}

// Resolves one measurement's ends; returns the reason it is invalid ("" when fine).
std::string resolve_one(Measurement* m, const Layout& layout, bool* source_bad) {
  const auto s = layout.find(m->source);
  const auto r = layout.find(m->receiver);
  *source_bad = true;
  if (!s) return "unknown id \"" + m->source + "\"";
  *source_bad = false;
  if (!r) return "unknown id \"" + m->receiver + "\"";
  if (m->source == m->receiver) return "receiver equals source";
  if (!r->is_sensor()) return "\"" + m->receiver + "\" is not a sensor";
  if (layout.element(*s).model.m() == 0) {
    *source_bad = true;
    return "\"" + m->source + "\" has no coils";
  }
  if (layout.sensor(r->sensor()).model.n() == 0) return "\"" + m->receiver + "\" measures nothing";
  m->source_ref = *s;
  m->receiver_ref = r->sensor();
  return "";
}

}  // namespace couplings_rules

using namespace couplings_rules;

namespace {
void check_bounded(const JsonCursor& c, const Eigen::MatrixXd& M, double bound, const char* what) {
  int r = 0, k = 0;
  if (first_unbounded(M, bound, &r, &k))
    c.at(r).at(k).fail(std::string(what) + " beyond 0.01 T is not a magnetometer reading");
}

// The noise model of one measurement: a full covariance (precedence) or sigma, or none.
void parse_noise(const JsonCursor& mc, Measurement* m, int n, int mm) {
  const int q = n * mm;
  if (mc.has("covariance")) {
    m->covariance = mc.at("covariance").matrix(q, q);
    m->diagonal = false;
    if (const char* why = covariance_problem(m->covariance)) mc.at("covariance").fail(why);
  } else if (mc.has("sigma")) {
    const JsonCursor sc = mc.at("sigma");
    const Eigen::MatrixXd s = sc.matrix(n, mm);
    for (int r = 0; r < n; ++r)
      for (int c = 0; c < mm; ++c)
        if (!sigma_ok(s(r, c))) sc.at(r).at(c).fail("sigma must be in [1e-24, 0.01] T");
    m->covariance = covariance_of_sigma(s);
    if (!m->covariance.allFinite()) sc.fail("sigma too large (its square overflows)");
  }
}
}  // namespace

Eigen::VectorXd flatten_row_major(const Eigen::MatrixXd& M) {
  Eigen::VectorXd v(M.size());
  for (int r = 0; r < M.rows(); ++r)
    for (int c = 0; c < M.cols(); ++c) v(r * M.cols() + c) = M(r, c);
  return v;
}

void resolve(CouplingSet* set, const Layout& layout, const std::string& what) {
  for (size_t i = 0; i < set->measurements.size(); ++i) {
    Measurement& m = set->measurements[i];
    bool source_bad = false;
    const std::string err = resolve_one(&m, layout, &source_bad);
    if (!err.empty())
      throw InputError(what + ": measurements[" + std::to_string(i) + "]." +
                       (source_bad ? "source" : "receiver") + ": " + err);
    const int n = layout.sensor(m.receiver_ref).model.n();
    const int mm = layout.element(m.source_ref).model.m();
    if (m.coupling.rows() != n || m.coupling.cols() != mm)
      throw InputError(what + ": measurements[" + std::to_string(i) + "].coupling: expected " +
                       std::to_string(n) + " x " + std::to_string(mm) + " for this pair");
  }
}

CouplingSet parse_couplings(const Json& j, const std::string& file, const Layout& layout) {
  const JsonCursor root(j, file);
  if (!j.is_object()) root.fail("expected a JSON object");
  const std::string format = root.at("format").string();
  if (format != "opmloc.couplings/1") {
    root.at("format").fail("expected \"opmloc.couplings/1\", got \"" + format + "\"");
  }
  CouplingSet set;
  const JsonCursor ms = root.at("measurements");
  const size_t k = ms.array_size();
  if (k == 0) ms.fail("no measurements");
  set.measurements.reserve(k);
  for (size_t i = 0; i < k; ++i) {
    const JsonCursor mc = ms.at(i);
    Measurement m;
    m.source = mc.at("source").string();
    m.receiver = mc.at("receiver").string();
    bool source_bad = false;
    const std::string err = resolve_one(&m, layout, &source_bad);
    if (!err.empty()) mc.at(source_bad ? "source" : "receiver").fail(err);
    const int n = layout.sensor(m.receiver_ref).model.n();
    const int mm = layout.element(m.source_ref).model.m();
    m.coupling = mc.at("coupling").matrix(n, mm);
    check_bounded(mc.at("coupling"), m.coupling, kMaxCoupling, "coupling");
    if (mc.has("quadrature")) {
      m.quadrature = mc.at("quadrature").matrix(n, mm);
      check_bounded(mc.at("quadrature"), m.quadrature, kMaxCoupling, "quadrature");
    }
    if (mc.has("frequency")) {
      const JsonCursor fc = mc.at("frequency");
      fc.array_size(mm, mm);
      for (int c = 0; c < mm; ++c) {
        const double f = fc.at(c).number();
        if (!frequency_ok(f)) fc.at(c).fail("a drive frequency in [0, 1e5] Hz");
        m.frequency.push_back(f);
      }
    }
    parse_noise(mc, &m, n, mm);
    set.measurements.push_back(std::move(m));
  }
  if (root.has("receivers")) take_receivers(root.at("receivers"), &set);
  if (root.has("diagnostics")) take_diagnostics(root.at("diagnostics"), &set);
  return set;
}

// The JSON is read (and hashed) always: it is the truth, and the binary companion beside
// it (io/couplings_bin.h) is used only when it was written for exactly these bytes.
CouplingSet read_couplings(const std::string& path, const Layout& layout) {
  const std::string text = read_file(path);
  if (std::optional<CouplingSet> fast = read_couplings_bin(path, text, layout)) return std::move(*fast);
  return parse_couplings(parse_json_text(text, path), path, layout);
}

Json couplings_to_json(const CouplingSet& set) {
  Json j;
  j["format"] = "opmloc.couplings/1";
  j["measurements"] = Json::array();
  for (const auto& m : set.measurements) {
    Json e;
    e["source"] = m.source;
    e["receiver"] = m.receiver;
    e["coupling"] = to_json(m.coupling);
    if (m.quadrature.size() > 0) e["quadrature"] = to_json(m.quadrature);
    if (!m.frequency.empty()) e["frequency"] = m.frequency;
    if (m.covariance.size() > 0) {
      // sigma always (the marginal standard deviations, what most readers use); the full
      // covariance in addition when the entries are correlated (it then takes precedence).
      Eigen::MatrixXd s(m.coupling.rows(), m.coupling.cols());
      for (int r = 0; r < s.rows(); ++r)
        for (int c = 0; c < s.cols(); ++c) {
          const int q = r * static_cast<int>(s.cols()) + c;
          s(r, c) = std::sqrt(m.covariance(q, q));
        }
      e["sigma"] = to_json(s);
      if (!m.diagonal) e["covariance"] = to_json(m.covariance);
    }
    j["measurements"].push_back(e);
  }
  if (!set.receivers.empty()) j["receivers"] = receivers_to_json(set.receivers);
  if (!set.diagnostics.empty()) j["diagnostics"] = diagnostics_to_json(set.diagnostics);
  j["opmloc_version"] = kVersion;  // provenance
  return j;
}

std::string value_problem(const Measurement& m) {
  const auto bounded = [](const Eigen::MatrixXd& M) { return (M.array().abs() <= kMaxCoupling).all(); };  // NaN: false
  if (m.coupling.size() == 0) return "no coupling";
  if (!bounded(m.coupling)) return "coupling beyond 0.01 T or not finite";
  if (m.quadrature.size() > 0 && !bounded(m.quadrature)) return "quadrature beyond 0.01 T or not finite";
  if (m.covariance.size() == 0) return "";
  if (m.covariance.rows() != m.coupling.size() || m.covariance.cols() != m.coupling.size())
    return "covariance of the wrong size";
  for (int q = 0; q < m.covariance.rows(); ++q) {
    const double s = std::sqrt(m.covariance(q, q));  // what the file's sigma will be
    if (!(s >= kMinSigma)) return "sigma " + format_number(s, "%.3g") + " T below 1e-24 T (or not finite)";
    if (!(s <= kMaxCoupling)) return "sigma " + format_number(s, "%.3g") + " T beyond 0.01 T (or not finite)";
  }
  if (!m.diagonal) {
    if (!m.covariance.allFinite()) return "covariance not finite";
    if (Eigen::LLT<Eigen::MatrixXd>(m.covariance).info() != Eigen::Success) return "covariance not positive definite";
  }
  return "";
}

void check_against_layout(const CouplingSet& set, const Layout& layout, const std::string& what) {
  for (size_t i = 0; i < set.measurements.size(); ++i) {
    const Measurement& m = set.measurements[i];
    const std::string key = what + ": measurements[" + std::to_string(i) + "]";
    Measurement r;
    r.source = m.source;
    r.receiver = m.receiver;
    bool source_bad = false;
    const std::string err = resolve_one(&r, layout, &source_bad);
    if (!err.empty()) throw InputError(key + (source_bad ? ".source: " : ".receiver: ") + err);
    const int n = layout.sensor(r.receiver_ref).model.n(), mm = layout.element(r.source_ref).model.m();
    if (m.coupling.rows() != n || m.coupling.cols() != mm)
      throw InputError(key + ".coupling: expected " + std::to_string(n) + " x " + std::to_string(mm) + " for this pair");
    if (m.quadrature.size() > 0 && (m.quadrature.rows() != n || m.quadrature.cols() != mm))
      throw InputError(key + ".quadrature: expected " + std::to_string(n) + " x " + std::to_string(mm));
    if (!m.frequency.empty() && static_cast<int>(m.frequency.size()) != mm)
      throw InputError(key + ".frequency: expected " + std::to_string(mm) + " entries");
    for (double f : m.frequency)
      if (!frequency_ok(f)) throw InputError(key + ".frequency: a drive frequency in [0, 1e5] Hz");
    const std::string why = value_problem(m);
    if (!why.empty()) throw InputError(key + ": " + why);
    if (m.covariance.size() > 0 && !m.diagonal) {
      const double asym = (m.covariance - m.covariance.transpose()).cwiseAbs().maxCoeff();
      if (asym > kSymmetryTolerance * m.covariance.cwiseAbs().maxCoeff())
        throw InputError(key + ".covariance: not symmetric");
    }
  }
}

// What parse_couplings would refuse, checked on the set in memory (the text round trip
// cost ~1 s for 16,000 pairs; couplings_text writes every double so that it reads back
// exactly, so the checks see the values the reader will see).
void check_readable(const CouplingSet& set, const Layout* layout, const std::string& what) {
  if (set.measurements.empty()) throw InputError(what + ": no measurements");
  if (layout) {
    check_against_layout(set, *layout, what);
    return;
  }
  for (size_t i = 0; i < set.measurements.size(); ++i) {
    const std::string why = value_problem(set.measurements[i]);
    if (!why.empty()) throw InputError(what + ": measurements[" + std::to_string(i) + "]: " + why);
  }
}

void write_couplings(const std::string& path, const CouplingSet& set, const Layout* layout) {
  {
    StageTimer t("write: check");
    check_readable(set, layout, path);
  }
  std::string text;
  {
    StageTimer t("write: text");
    text = couplings_text(set, path);
  }
  {
    StageTimer t("write: file");
    write_text_file(path, text);
  }
  StageTimer t("write: companion");
  write_couplings_bin(path, set, text);
}

void write_couplings(const std::string& path, const CouplingSet& set) { write_couplings(path, set, nullptr); }

namespace {

// The keys of a receiver entry that ReceiverEstimate holds (the couplings file's names).
const char* const kReceiverKeys[] = {"delay_s",         "delay_std_s",          "common_delay_s",     "bandwidth_hz",
                                     "bandwidth_std_hz", "bandwidth_bound_hz",  "gain_curvature_std", "gain_curvature_bound",
                                     "phase_chi2",       "frequencies",         "identified",         "fits"};

// A receiver entry's keys: each known one read into its field (an InputError when it is
// not of its type), the others kept as text; the known ones it lacks noted as absent.
ReceiverEstimate receiver_from_json(const JsonCursor& c) {
  if (!c.json().is_object()) c.fail("expected an object");
  ReceiverEstimate r;
  for (const char* k : kReceiverKeys)
    if (!c.json().contains(k)) r.absent.insert(k);
  Json extra = Json::object();
  for (auto it = c.json().begin(); it != c.json().end(); ++it) {
    const std::string& k = it.key();
    const JsonCursor v = c.at(k);
    const auto flag = [&] {
      if (!v.json().is_boolean()) v.fail("expected true or false");
      return v.json().get<bool>();
    };
    if (k == "delay_s") r.delay = v.number();
    else if (k == "delay_std_s") r.delay_std = v.number();
    else if (k == "common_delay_s") r.common_delay = v.number();
    else if (k == "bandwidth_hz") r.bandwidth = v.number();
    else if (k == "bandwidth_std_hz") r.bandwidth_std = v.number();
    else if (k == "bandwidth_bound_hz") r.bandwidth_bound = v.number();
    else if (k == "gain_curvature_std") r.gain_curvature_std = v.number();
    else if (k == "gain_curvature_bound") r.gain_curvature_bound = v.number();
    else if (k == "phase_chi2") r.phase_chi2 = v.number();
    else if (k == "frequencies") {
      const double f = v.number_in(0, 1e9, "drive frequencies");
      if (f != std::floor(f)) v.fail("expected a whole number of drive frequencies");
      r.frequencies = static_cast<int>(f);
    }
    else if (k == "identified") r.identified = v.string();
    else if (k == "fits") r.fits = flag();
    else extra[k] = it.value();
  }
  if (!extra.empty()) r.extra = extra.dump();
  return r;
}

}  // namespace

namespace couplings_rules {

std::map<std::string, ReceiverEstimate> receivers_from_cursor(const JsonCursor& c) {
  if (!c.json().is_object()) c.fail("expected an object of receiver ids");
  std::map<std::string, ReceiverEstimate> out;
  for (auto it = c.json().begin(); it != c.json().end(); ++it) out[it.key()] = receiver_from_json(c.at(it.key()));
  return out;
}

}  // namespace couplings_rules

std::map<std::string, ReceiverEstimate> receivers_from_json(const Json& j, const std::string& what) {
  return receivers_from_cursor(JsonCursor(j, what, "receivers"));
}

Json receivers_to_json(const std::map<std::string, ReceiverEstimate>& receivers) {
  Json j = Json::object();
  for (const auto& [id, r] : receivers) {
    Json e = r.extra.empty() ? Json::object() : Json::parse(r.extra);
    e["delay_s"] = r.delay;
    e["delay_std_s"] = r.delay_std;
    e["common_delay_s"] = r.common_delay;
    e["bandwidth_hz"] = r.bandwidth;
    e["bandwidth_std_hz"] = r.bandwidth_std;
    e["gain_curvature_std"] = r.gain_curvature_std;
    if (r.bandwidth_bound > 0) e["bandwidth_bound_hz"] = r.bandwidth_bound;
    if (r.gain_curvature_bound > 0) e["gain_curvature_bound"] = r.gain_curvature_bound;
    e["phase_chi2"] = r.phase_chi2;
    e["frequencies"] = r.frequencies;
    e["identified"] = r.identified;
    e["fits"] = r.fits;
    for (const std::string& k : r.absent) e.erase(k);  // what the file did not say stays unsaid
    j[id] = std::move(e);
  }
  return j;
}

Json diagnostics_to_json(const std::vector<Diagnostic>& diagnostics) {
  Json j = Json::array();
  for (const Diagnostic& d : diagnostics) j.push_back(diagnostic_to_json(d));
  return j;
}

}  // namespace opmloc
