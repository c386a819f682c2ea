// opmloc/physics/loop_field.h — exact field of a circular current loop and of a point
// dipole, templated on the scalar type (double or ceres::Jet).
//
// Loop of radius a carrying current I (A; multiply by the number of turns), centred at
// the origin, normal u (unit), positive current right-handed about u. For a point d
// write z = u.d, rho_vec = d - z u, rho = |rho_vec| and
//   alpha^2 = (rho - a)^2 + z^2,   beta^2 = (rho + a)^2 + z^2,
//   m = k^2 = 4 a rho / beta^2,    k_c = sqrt(1 - m) = alpha / beta.
// The textbook form (Simpson et al. 2001)
//   B_z   = mu0 I / (2 pi alpha^2 beta) [(a^2 - r^2) E(m) + alpha^2 K(m)]
//   B_rho = mu0 I z / (2 pi alpha^2 beta rho) [(a^2 + r^2) E(m) - alpha^2 K(m)]
// cancels catastrophically far from the loop (both brackets are O(m) differences of
// O(1) terms) and is 0/0 on the axis. We rewrite it with the associate integrals
// B(m) = (E - k_c^2 K)/m and D(m) = (K - E)/m, and compute everything from one
// arithmetic-geometric mean (AGM) with c_{n+1} = c_n^2 / (4 a_{n+1}), c_0^2 = m:
//   K = pi / (2 a_inf),   s = sum_{n>=1} 2^n (c_n / m)^2   (all terms positive),
//   (2 - m) K - 2 E = K m^2 s,   B = K (1 - m s) / 2,   D = K (1 + m s) / 2.
// Then, exactly,
//   B_z         = mu0 I a K / (pi alpha^2 beta) * [a + rho m s - (a + rho) m (1 + m s) / 2]
//   B_rho / rho = 2 mu0 I a^2 z K (1 - 2 s + m s) / (pi alpha^2 beta^3)
//   B = B_z u + (B_rho / rho) rho_vec,
// which is free of cancellation from the loop's neighbourhood out to d/a -> infinity
// (the bracket terms of B_z stay within a factor 4 of the result; 1 - 2s + ms -> 3/4) and
// regular on the axis. Near the wire (m -> 1) the loss is only logarithmic (K ~ ln 4/k_c).
//
// Units: a in m, I in A, d in m, B in T.
#pragma once

#include <cmath>

#include "physics/scalar.h"

namespace opmloc {

/// K(m) and s(m) of the header comment, from one AGM. m in [0, 1), kc = sqrt(1 - m)
/// supplied separately (alpha / beta) because it is known without cancellation.
template <class T>
inline void loop_agm(const T& m, const T& kc, T* K, T* s) {
  using std::abs;
  using std::sqrt;
  T a = (T(1.0) + kc) * 0.5;  // a_1
  T b = sqrt(kc);             // b_1 = sqrt(a_0 b_0), a_0 = 1
  T u = 0.25 / a;             // u_1 = c_1 / m
  T sum = 2.0 * u * u;
  double pow2 = 2.0;
  for (int n = 1; n < 40; ++n) {
    const double gap = scalar_part(a) - scalar_part(b);
    const double last = pow2 * scalar_part(u) * scalar_part(u);
    if (gap <= 1e-15 * scalar_part(a) && last <= 1e-18 * scalar_part(sum)) break;
    const T an = (a + b) * 0.5;
    b = sqrt(a * b);
    a = an;
    u = m * u * u / (4.0 * a);
    pow2 *= 2.0;
    sum += pow2 * u * u;
  }
  *K = kPi / (2.0 * a);
  *s = sum;
}

/// Bz and F = B_rho / rho of a loop (radius a, current I) at cylindrical (rho, z): the
/// scalar core of loop_field, templated for Dual2.
template <class T>
inline void loop_field_cylindrical(double a, double I, const T& rho, const T& z, T* Bz, T* F) {
  using std::sqrt;
  const T alpha2 = (rho - a) * (rho - a) + z * z;
  const T beta2 = (rho + a) * (rho + a) + z * z;
  const T beta = sqrt(beta2);
  const T m = 4.0 * a * rho / beta2;
  const T kc = sqrt(alpha2) / beta;
  T K, s;
  loop_agm(m, kc, &K, &s);
  const T pref = (kMu0 * I * a / kPi) * K / (alpha2 * beta);
  *Bz = pref * (a + rho * m * s - (a + rho) * m * (1.0 + m * s) * 0.5);
  *F = pref * (2.0 * a) * z * (1.0 - 2.0 * s + m * s) / beta2;
}

/// Field (T) at d of a loop of radius `a` (m) with axis `u` (unit) and current `I` (A).
/// Singular only on the wire itself.
template <class T, class U>
inline Vec3<T> loop_field(double a, double I, const Vec3<U>& u, const Vec3<T>& d) {
  using std::sqrt;
  const Vec3<T> uT = u.template cast<T>();
  const T z = uT.dot(d);
  const Vec3<T> rho_vec = d - z * uT;
  const T rho2 = rho_vec.squaredNorm();
  // On the axis exactly, rho has no derivative; the field is even in rho, so a constant
  // 0 gives the right value and the right first derivatives.
  const T rho = scalar_part(rho2) > 0.0 ? T(sqrt(rho2)) : T(0.0);
  T Bz, F;
  loop_field_cylindrical(a, I, rho, z, &Bz, &F);
  return Bz * uT + F * rho_vec;
}

// Forward-mode derivative in two variables (rho, z) with plain inline arithmetic: the
// scalar part of the loop field differentiated without ceres::Jet's Eigen vector (the
// field gradient of every Jacobian of the estimators goes through here).
struct Dual2 {
  double a = 0, dr = 0, dz = 0;
  Dual2() = default;
  Dual2(double v) : a(v) {}  // NOLINT: a constant, as Jet's T(x)
  Dual2(double v, double r, double z) : a(v), dr(r), dz(z) {}
  Dual2& operator+=(const Dual2& y) { a += y.a; dr += y.dr; dz += y.dz; return *this; }
};
inline Dual2 operator+(const Dual2& x, const Dual2& y) { return {x.a + y.a, x.dr + y.dr, x.dz + y.dz}; }
inline Dual2 operator-(const Dual2& x, const Dual2& y) { return {x.a - y.a, x.dr - y.dr, x.dz - y.dz}; }
inline Dual2 operator*(const Dual2& x, const Dual2& y) { return {x.a * y.a, x.dr * y.a + x.a * y.dr, x.dz * y.a + x.a * y.dz}; }
inline Dual2 operator*(double k, const Dual2& x) { return {k * x.a, k * x.dr, k * x.dz}; }
inline Dual2 operator*(const Dual2& x, double k) { return k * x; }
inline Dual2 operator+(const Dual2& x, double k) { return {x.a + k, x.dr, x.dz}; }
inline Dual2 operator+(double k, const Dual2& x) { return x + k; }
inline Dual2 operator-(const Dual2& x, double k) { return {x.a - k, x.dr, x.dz}; }
inline Dual2 operator-(double k, const Dual2& x) { return {k - x.a, -x.dr, -x.dz}; }
inline Dual2 operator/(const Dual2& x, const Dual2& y) {
  const double q = x.a / y.a, iy = 1.0 / y.a;
  return {q, (x.dr - q * y.dr) * iy, (x.dz - q * y.dz) * iy};
}
inline Dual2 operator/(const Dual2& x, double k) { return (1.0 / k) * x; }
inline Dual2 operator/(double k, const Dual2& y) {
  const double q = k / y.a, g = -q / y.a;
  return {q, g * y.dr, g * y.dz};
}
inline Dual2 sqrt(const Dual2& x) {
  const double s = std::sqrt(x.a), h = 0.5 / s;
  return {s, h * x.dr, h * x.dz};
}
inline double scalar_part(const Dual2& x) { return x.a; }


/// Field B of a loop (axis u, centre at the origin) at d and its gradient G = dB/dd,
/// analytically from the cylindrical derivatives (B = Bz u + F rho_vec, rho_vec = d - z u):
///   G = u (dBz/dz u + dBz/drho rho_hat)^T + rho_vec (dF/dz u + dF/drho rho_hat)^T + F (I - u u^T).
/// On the axis (rho = 0) rho is held at 0 as in loop_field: the field is even in rho.
inline void loop_field_gradient(double a, double I, const Vec3d& u, const Vec3d& d, Vec3d* B, Mat3d* G) {
  const double z = u.dot(d);
  const Vec3d rv = d - z * u;
  const double rho2 = rv.squaredNorm();
  const double rho = rho2 > 0.0 ? std::sqrt(rho2) : 0.0;
  Dual2 Bz, F;
  loop_field_cylindrical<Dual2>(a, I, Dual2(rho, 1.0, 0.0), Dual2(z, 0.0, 1.0), &Bz, &F);
  *B = Bz.a * u + F.a * rv;
  const Vec3d rhat = rho > 0.0 ? Vec3d(rv / rho) : Vec3d::Zero();
  const Vec3d gBz = Bz.dz * u + Bz.dr * rhat, gF = F.dz * u + F.dr * rhat;
  *G = u * gBz.transpose() + rv * gF.transpose() + F.a * (Mat3d::Identity() - u * u.transpose());
}

/// Field (T) at r of a point dipole of moment `mom` (A m^2, vector) at the origin:
/// B = mu0 / (4 pi |r|^5) (3 (mom.r) r - |r|^2 mom).
template <class T, class U>
inline Vec3<T> dipole_field(const Vec3<U>& mom, const Vec3<T>& r) {
  using std::sqrt;
  const Vec3<T> mT = mom.template cast<T>();
  const T r2 = r.squaredNorm();
  const T inv_r = 1.0 / sqrt(r2);
  const T inv_r5 = inv_r * inv_r * inv_r / r2;
  return (kMu0 / (4.0 * kPi)) * inv_r5 * (3.0 * mT.dot(r) * r - r2 * mT);
}

}  // namespace opmloc
