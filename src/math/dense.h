// opmloc/math/dense.h — the large dense kernels, on LAPACK (Debian's reference or
// OpenBLAS-backed liblapack): the inverse of a symmetric positive-definite matrix with an
// estimate of its reciprocal condition number (dpotrf, dpocon, dpotri).
#pragma once

#include <Eigen/Core>

namespace opmloc {

/// Replaces A (symmetric positive definite, n x n) by its inverse. Returns false (A then
/// unspecified) when the Cholesky factorisation fails; *rcond receives the reciprocal
/// condition number estimate in the 1-norm.
bool spd_inverse(Eigen::MatrixXd* A, double* rcond);

}  // namespace opmloc
