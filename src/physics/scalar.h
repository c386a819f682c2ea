// opmloc/physics/scalar.h — helpers that let the forward model be written once for
// `double` and for `ceres::Jet` (automatic differentiation).
//
// `scalar_part(x)` returns the value of x as a double: x itself for a double, x.a for a
// Jet. Use it only for control flow (convergence tests, branch choices), never inside
// the arithmetic whose derivative matters.
#pragma once

#include <Eigen/Dense>

namespace opmloc {

inline double scalar_part(double x) { return x; }

template <class J>
inline auto scalar_part(const J& jet) -> decltype(scalar_part(jet.a)) {
  return scalar_part(jet.a);
}

template <class T>
using Vec3 = Eigen::Matrix<T, 3, 1>;
template <class T>
using Mat3 = Eigen::Matrix<T, 3, 3>;

/// At most 3 x 3: n receiver axes (rows) x m source coils (columns).
template <class T>
using CouplingMatrix = Eigen::Matrix<T, Eigen::Dynamic, Eigen::Dynamic, 0, 3, 3>;

using Vec3d = Vec3<double>;
using Mat3d = Mat3<double>;

inline constexpr double kPi = 3.14159265358979323846;
inline constexpr double kTwoPi = 2 * kPi;
/// Vacuum permeability (T m / A): the classical 4 pi 1e-7 (CODATA 2018 differs by
/// 5.4e-10 relative, far below any measurement; the classical value keeps files
/// bit-comparable with other implementations).
inline constexpr double kMu0 = 4.0e-7 * kPi;

}  // namespace opmloc
