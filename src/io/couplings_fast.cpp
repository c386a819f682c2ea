#include "io/couplings_fast.h"
#include "opmloc_version.h"

#include <charconv>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <algorithm>
#include <unordered_map>

#include "io/couplings_check.h"
#include "io/file_guard.h"
#include "io/file_util.h"
#include "io/parallel.h"

namespace opmloc {

namespace {


// ----------------------------------------------------------------- the JSON text
// A number as nlohmann writes it: shortest round trip, integral values with ".0".
void put_number(std::string* out, double v, const std::string& key) {
  if (!std::isfinite(v)) throw InputError(key + ": the result is not finite; nothing written");
  char buf[40];
  const auto r = std::to_chars(buf, buf + sizeof buf, v);
  out->append(buf, r.ptr);
  if (std::memchr(buf, '.', r.ptr - buf) == nullptr && std::memchr(buf, 'e', r.ptr - buf) == nullptr) out->append(".0");
}

void put_matrix(std::string* out, const Eigen::MatrixXd& M, const std::string& key) {
  out->push_back('[');
  for (int r = 0; r < M.rows(); ++r) {
    out->append(r ? ",[" : "[");
    for (int c = 0; c < M.cols(); ++c) {
      if (c) out->push_back(',');
      put_number(out, M(r, c), key);
    }
    out->push_back(']');
  }
  out->push_back(']');
}

// One measurement, its keys in nlohmann's (sorted) order.
void put_measurement(std::string* out, const Measurement& m, const std::string& key,
                     std::unordered_map<std::string, std::string>* quoted) {
  const auto q = [&](const std::string& id) -> const std::string& {
    auto it = quoted->find(id);
    if (it == quoted->end()) it = quoted->emplace(id, Json(id).dump()).first;
    return it->second;
  };
  out->append("{\"coupling\":");
  put_matrix(out, m.coupling, key + ".coupling");
  if (m.covariance.size() > 0 && !m.diagonal) {
    out->append(",\"covariance\":");
    put_matrix(out, m.covariance, key + ".covariance");
  }
  if (!m.frequency.empty()) {
    out->append(",\"frequency\":[");
    for (size_t k = 0; k < m.frequency.size(); ++k) {
      if (k) out->push_back(',');
      put_number(out, m.frequency[k], key + ".frequency");
    }
    out->push_back(']');
  }
  if (m.quadrature.size() > 0) {
    out->append(",\"quadrature\":");
    put_matrix(out, m.quadrature, key + ".quadrature");
  }
  out->append(",\"receiver\":").append(q(m.receiver));
  if (m.covariance.size() > 0) {
    out->append(",\"sigma\":");
    put_matrix(out, sigma_of(m), key + ".sigma");
  }
  out->append(",\"source\":").append(q(m.source)).push_back('}');
}

}  // namespace

Eigen::MatrixXd sigma_of(const Measurement& m) {
  Eigen::MatrixXd s(m.coupling.rows(), m.coupling.cols());
  for (int r = 0; r < s.rows(); ++r)
    for (int c = 0; c < s.cols(); ++c) {
      const int q = r * static_cast<int>(s.cols()) + c;
      s(r, c) = std::sqrt(m.covariance(q, q));
    }
  return s;
}

std::string couplings_text(const CouplingSet& set, const std::string& what) {
  std::string out;
  out.append("{");
  if (!set.diagnostics.empty()) out.append("\"diagnostics\":").append(diagnostics_to_json(set.diagnostics).dump()).append(",\n");
  out.append("\"format\":\"opmloc.couplings/1\",\n\"measurements\":[");
  // The measurements in a few chunks formatted on every core (io/parallel.h), joined in
  // order: the text does not depend on the threads.
  const size_t k = set.measurements.size(), chunks = std::min<size_t>(k, 8);
  std::vector<std::string> parts(chunks);
  parallel_for(chunks, 0, [&](size_t c) {
    std::unordered_map<std::string, std::string> quoted;
    std::string& part = parts[c];
    const size_t a = c * k / chunks, b = (c + 1) * k / chunks;
    part.reserve((b - a) * 2048);  // ~1.6 kB per 3 x 3 pair: no regrowth
    for (size_t i = a; i < b; ++i) {
      part.append(i ? ",\n" : "\n");
      put_measurement(&part, set.measurements[i], what + ": measurements[" + std::to_string(i) + "]", &quoted);
    }
  });
  size_t total = out.size() + 4096 + set.receivers.size() * 512;
  for (const auto& p : parts) total += p.size();
  out.reserve(total);
  for (auto& p : parts) {
    out.append(p);
    std::string().swap(p);
  }
  out.append("\n],\n\"opmloc_version\":").append(Json(kVersion).dump());
  if (!set.receivers.empty()) out.append(",\n\"receivers\":").append(receivers_to_json(set.receivers).dump());
  out.append("}\n");
  return out;
}

}  // namespace opmloc
