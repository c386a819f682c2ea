// opmloc/math/dense.h — the large dense kernels, on LAPACK (Debian's reference or
// OpenBLAS-backed liblapack): the inverse of a symmetric positive-definite matrix with an
// estimate of its reciprocal condition number (dpotrf, dpocon, dpotri).
#pragma once

#include <vector>

#include <Eigen/Cholesky>
#include <Eigen/Core>

namespace opmloc {

/// Replaces A (symmetric positive definite, n x n) by its inverse. Returns false (A then
/// unspecified) when the Cholesky factorisation fails; *rcond receives the reciprocal
/// condition number estimate in the 1-norm.
bool spd_inverse(Eigen::MatrixXd* A, double* rcond);

/// A B by BLAS dgemm (threaded when the BLAS is OpenBLAS's pthread build).
Eigen::MatrixXd blas_product(const Eigen::MatrixXd& A, const Eigen::MatrixXd& B);
/// G G^T (symmetric, both triangles) by BLAS dsyrk: half the flops of a product.
Eigen::MatrixXd blas_gram(const Eigen::MatrixXd& G);

/// The blocks of F^-1 that a covariance reads, for F symmetric positive definite whose
/// rows split into `kept` ones and disjoint `groups` with F(g, g') = 0 between distinct
/// groups (F = [A B; B^T C] with C block diagonal): by the Schur complement
/// S = A - B C^-1 B^T,
///   F^-1(kept, kept) = S^-1,   F^-1(kept, g) = -S^-1 B_g C_g^-1,
///   F^-1(g, g) = C_g^-1 + C_g^-1 B_g^T S^-1 B_g C_g^-1,
/// in about K^3 + 2 K^2 E flops instead of (K + E)^3 (K kept, E grouped rows; on 128
/// sensors calibrated, K = 1,900 and E = 1,280). The blocks between two groups are not formed.
struct PartitionedInverse {
  std::vector<int> kept;                     ///< rows of F outside every group, ascending
  std::vector<std::vector<int>> groups;      ///< rows of F per group
  Eigen::MatrixXd kept_block;                ///< F^-1(kept, kept)
  std::vector<Eigen::MatrixXd> cross;        ///< per group: F^-1(kept, g)
  std::vector<Eigen::MatrixXd> group_block;  ///< per group: F^-1(g, g)
  // What partitioned_solve needs, on F scaled to unit diagonal (Fs = D F D, D = diag(scale)):
  Eigen::VectorXd scale;                             ///< D's diagonal, every row of F
  std::vector<Eigen::LLT<Eigen::MatrixXd>> group_factor;  ///< per group: Cs_g = L_g L_g^T
  Eigen::MatrixXd kept_by_group;                     ///< W = [Bs_g L_g^-T ...]: kept x grouped rows
};

/// Whether F(g, g') = 0 exactly for every pair of distinct groups (the precondition above).
bool groups_decoupled(const Eigen::MatrixXd& F, const std::vector<std::vector<int>>& groups);

/// Fills *out (groups as given, each non-empty; F's rows in at most one group). Returns
/// false when F is not positive definite (a group's block or S fails its Cholesky);
/// *rcond receives the smaller of the reciprocal condition numbers of S and of the
/// groups' blocks (1-norm estimates), computed on F scaled to unit diagonal.
bool partitioned_spd_inverse(const Eigen::MatrixXd& F, const std::vector<std::vector<int>>& groups,
                             PartitionedInverse* out, double* rcond);

/// F^-1 g from a partitioned inverse: the kept rows from its blocks, d_a = F^-1(kept, :) g,
/// then each group from its own rows of F d = g, d_g = C_g^-1 (g_g - B_g^T d_a), with the
/// groups' factors kept from the inversion (no factorization).
Eigen::VectorXd partitioned_solve(const PartitionedInverse& P, const Eigen::VectorXd& g);

}  // namespace opmloc
