#include "estimation/loss.h"

#include <cmath>
#include <limits>

#include <ceres/loss_function.h>

#include "io/file_util.h"
#include "io/input_error.h"

namespace opmloc {

namespace {

// The Student-t loss of an edge of d residuals: rho(s) = (nu + d) log(1 + s / nu).
class StudentTLoss final : public ceres::LossFunction {
 public:
  StudentTLoss(double nu, int d) : loss_(Loss::student_t(nu)), d_(d) {}
  void Evaluate(double s, double rho[3]) const override { loss_.evaluate(s, d_, rho); }

 private:
  Loss loss_;
  int d_;
};

}  // namespace

const char* to_string(LossKind k) {
  switch (k) {
    case LossKind::kGaussian: return "none";
    case LossKind::kHuber: return "huber";
    case LossKind::kStudentT: return "student";
    case LossKind::kCauchy: return "cauchy";
  }
  return "none";
}

std::string to_string(const Loss& l) {
  if (!l.robust()) return to_string(l.kind);
  return std::string(to_string(l.kind)) + ":" + strformat("%g", l.param);
}

Loss loss_from_string(const std::string& s) {
  const std::string expected = "loss: expected none, huber:K, student:NU or cauchy:C, got \"" + s + "\"";
  if (s == "none") return Loss::gaussian();
  const auto colon = s.find(':');
  if (colon == std::string::npos) throw InputError(expected);
  const std::string kind = s.substr(0, colon), arg = s.substr(colon + 1);
  double v = 0;
  try {
    size_t used = 0;
    v = std::stod(arg, &used);
    if (used != arg.size()) throw std::invalid_argument(arg);
  } catch (const std::exception&) {
    throw InputError(expected);
  }
  Loss l;
  for (const LossKind k : {LossKind::kHuber, LossKind::kStudentT, LossKind::kCauchy})
    if (kind == to_string(k)) l = Loss{k, v};
  if (!l.robust()) throw InputError(expected);
  l.validate();
  return l;
}

void Loss::validate() const {
  if (!robust()) return;
  if (!(param > 0) || !std::isfinite(param))
    throw InputError(std::string("loss: the ") + (kind == LossKind::kStudentT ? "degrees of freedom" : "scale") +
                     " of the " + to_string(kind) + " loss must be positive and finite, got " + strformat("%g", param));
}

void Loss::evaluate(double s, int d, double rho[3]) const {
  constexpr double kTiny = std::numeric_limits<double>::min();  // rho' > 0, as Ceres asks
  switch (kind) {
    case LossKind::kGaussian:
      rho[0] = s, rho[1] = 1.0, rho[2] = 0.0;
      return;
    case LossKind::kHuber: {
      const double k = param;
      if (s <= k * k) {
        rho[0] = s, rho[1] = 1.0, rho[2] = 0.0;
        return;
      }
      const double r = std::sqrt(s);
      rho[0] = 2.0 * k * r - k * k;
      rho[1] = std::max(kTiny, k / r);
      rho[2] = -rho[1] / (2.0 * s);
      return;
    }
    case LossKind::kStudentT: {
      const double nu = param, a = nu + d, inv = 1.0 / (nu + s);
      rho[0] = a * std::log1p(s / nu);
      rho[1] = std::max(kTiny, a * inv);
      rho[2] = -a * inv * inv;
      return;
    }
    case LossKind::kCauchy: {
      const double b = param * param, inv = 1.0 / (1.0 + s / b);
      rho[0] = b * std::log1p(s / b);
      rho[1] = std::max(kTiny, inv);
      rho[2] = -inv * inv / b;
      return;
    }
  }
}

double Loss::rho(double s, int d) const {
  double r[3];
  evaluate(s, d, r);
  return r[0];
}

double Loss::weight(double s, int d) const {
  if (!robust()) return 1.0;
  double r[3];
  evaluate(s, d, r);
  return r[1];
}

ceres::LossFunction* make_ceres_loss(const Loss& l, int d) {
  switch (l.kind) {
    case LossKind::kGaussian: return nullptr;
    case LossKind::kHuber: return new ceres::HuberLoss(l.param);
    case LossKind::kStudentT: return new StudentTLoss(l.param, d);
    case LossKind::kCauchy: return new ceres::CauchyLoss(l.param);
  }
  return nullptr;
}

}  // namespace opmloc
