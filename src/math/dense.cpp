#include "math/dense.h"

#include <vector>

#include <Eigen/Cholesky>

extern "C" {
void dpotrf_(const char* uplo, const int* n, double* a, const int* lda, int* info);
void dpocon_(const char* uplo, const int* n, const double* a, const int* lda, const double* anorm, double* rcond,
             double* work, int* iwork, int* info);
void dpotri_(const char* uplo, const int* n, double* a, const int* lda, int* info);
void dsyrk_(const char* uplo, const char* trans, const int* n, const int* k, const double* alpha, const double* a,
            const int* lda, const double* beta, double* c, const int* ldc);
void dgemm_(const char* transa, const char* transb, const int* m, const int* n, const int* k, const double* alpha,
            const double* a, const int* lda, const double* b, const int* ldb, const double* beta, double* c,
            const int* ldc);
}

namespace opmloc {

bool spd_inverse(Eigen::MatrixXd* A, double* rcond) {
  const int n = static_cast<int>(A->rows());
  if (n == 0) {
    *rcond = 1.0;
    return true;
  }
  const double anorm = A->cwiseAbs().colwise().sum().maxCoeff();  // 1-norm
  const char uplo = 'L';
  int info = 0;
  dpotrf_(&uplo, &n, A->data(), &n, &info);
  if (info != 0) return false;
  std::vector<double> work(3 * static_cast<size_t>(n));
  std::vector<int> iwork(n);
  dpocon_(&uplo, &n, A->data(), &n, &anorm, rcond, work.data(), iwork.data(), &info);
  if (info != 0) return false;
  dpotri_(&uplo, &n, A->data(), &n, &info);
  if (info != 0) return false;
  A->triangularView<Eigen::StrictlyUpper>() = A->transpose();  // dpotri fills the lower triangle
  return true;
}

namespace {

// C = alpha A A^T + beta C, lower triangle (BLAS dsyrk).
void syrk_lower(double alpha, const Eigen::MatrixXd& A, double beta, Eigen::MatrixXd* C) {
  const int n = static_cast<int>(A.rows()), k = static_cast<int>(A.cols());
  if (n == 0 || k == 0) return;
  const char uplo = 'L', trans = 'N';
  dsyrk_(&uplo, &trans, &n, &k, &alpha, A.data(), &n, &beta, C->data(), &n);
}

// C = A B (BLAS dgemm).
Eigen::MatrixXd gemm(const Eigen::MatrixXd& A, const Eigen::MatrixXd& B) {
  Eigen::MatrixXd C = Eigen::MatrixXd::Zero(A.rows(), B.cols());
  const int m = static_cast<int>(A.rows()), n = static_cast<int>(B.cols()), k = static_cast<int>(A.cols());
  if (m == 0 || n == 0 || k == 0) return C;
  const char no = 'N';
  const double one = 1.0, zero = 0.0;
  dgemm_(&no, &no, &m, &n, &k, &one, A.data(), &m, B.data(), &k, &zero, C.data(), &m);
  return C;
}

}  // namespace

Eigen::MatrixXd blas_product(const Eigen::MatrixXd& A, const Eigen::MatrixXd& B) { return gemm(A, B); }

Eigen::MatrixXd blas_gram(const Eigen::MatrixXd& G) {
  Eigen::MatrixXd C = Eigen::MatrixXd::Zero(G.rows(), G.rows());
  syrk_lower(1.0, G, 0.0, &C);
  C.triangularView<Eigen::StrictlyUpper>() = C.transpose();
  return C;
}

namespace {

std::vector<int> kept_rows(int n, const std::vector<std::vector<int>>& groups) {
  std::vector<bool> grouped(n, false);
  for (const auto& g : groups)
    for (int i : g) grouped[i] = true;
  std::vector<int> kept;
  for (int i = 0; i < n; ++i)
    if (!grouped[i]) kept.push_back(i);
  return kept;
}

// The groups' Cholesky factors and W = [B_1 L_1^-T, ..., B_G L_G^-T] (K x E), so that
// W W^T = B C^-1 B^T, all of the scaled F: diag(d) F diag(d). False when a group's
// block is not positive definite.
bool factor_groups(const Eigen::MatrixXd& F, const Eigen::VectorXd& d, const PartitionedInverse& out,
                   std::vector<Eigen::LLT<Eigen::MatrixXd>>* llt, Eigen::MatrixXd* W, double* rcond) {
  int E = 0;
  for (const auto& g : out.groups) E += static_cast<int>(g.size());
  *W = Eigen::MatrixXd(out.kept.size(), E);
  const Eigen::VectorXd dk = d(out.kept);
  int col = 0;
  for (const auto& g : out.groups) {
    const Eigen::VectorXd dg = d(g);
    llt->emplace_back(dg.asDiagonal() * F(g, g) * dg.asDiagonal());
    if (llt->back().info() != Eigen::Success) return false;
    *rcond = std::min(*rcond, llt->back().rcond());
    const Eigen::MatrixXd Bt = dg.asDiagonal() * F(g, out.kept) * dk.asDiagonal();  // |g| x K: B_g^T
    W->middleCols(col, g.size()) = llt->back().matrixL().solve(Bt).transpose();
    col += static_cast<int>(g.size());
  }
  return true;
}

// The blocks of the scaled inverse back to F^-1's: (diag(d) F diag(d))^-1 = diag(d)^-1 F^-1 diag(d)^-1.
void unscale(const Eigen::VectorXd& d, PartitionedInverse* out) {
  const Eigen::VectorXd dk = d(out->kept);
  out->kept_block.array().colwise() *= dk.array();
  out->kept_block.array().rowwise() *= dk.transpose().array();
  for (size_t g = 0; g < out->groups.size(); ++g) {
    const Eigen::VectorXd dg = d(out->groups[g]);
    out->cross[g].array().colwise() *= dk.array();
    out->cross[g].array().rowwise() *= dg.transpose().array();
    out->group_block[g].array().colwise() *= dg.array();
    out->group_block[g].array().rowwise() *= dg.transpose().array();
  }
}

}  // namespace

bool groups_decoupled(const Eigen::MatrixXd& F, const std::vector<std::vector<int>>& groups) {
  for (size_t g = 0; g < groups.size(); ++g)
    for (int j : groups[g])
      for (size_t h = 0; h < groups.size(); ++h)
        if (h != g)
          for (int i : groups[h])
            if (F(i, j) != 0.0) return false;
  return true;
}

bool partitioned_spd_inverse(const Eigen::MatrixXd& F, const std::vector<std::vector<int>>& groups,
                             PartitionedInverse* out, double* rcond) {
  out->groups = groups;
  out->kept = kept_rows(static_cast<int>(F.rows()), groups);
  *rcond = 1.0;
  // Scaled to unit diagonal (metres against radians against relative gains) for the
  // conditioning tests, as spd_inverse's callers do.
  const Eigen::VectorXd d = F.diagonal().cwiseMax(1e-300).cwiseSqrt().cwiseInverse();
  std::vector<Eigen::LLT<Eigen::MatrixXd>> llt;
  Eigen::MatrixXd W;
  if (!factor_groups(F, d, *out, &llt, &W, rcond)) return false;
  const Eigen::VectorXd dk = d(out->kept);
  Eigen::MatrixXd S = dk.asDiagonal() * F(out->kept, out->kept) * dk.asDiagonal();
  syrk_lower(-1.0, W, 1.0, &S);  // S = A - W W^T (lower)
  S.triangularView<Eigen::StrictlyUpper>() = S.transpose();
  double rcond_s = 0;
  if (!spd_inverse(&S, &rcond_s)) return false;
  *rcond = std::min(*rcond, rcond_s);
  const Eigen::MatrixXd Y = gemm(S, W);  // S^-1 W: K x E
  out->cross.clear();
  out->group_block.clear();
  int col = 0;
  for (size_t g = 0; g < groups.size(); ++g) {
    const int n = static_cast<int>(groups[g].size());
    const auto Lg = llt[g].matrixL();
    const Eigen::MatrixXd Yg = Y.middleCols(col, n);  // S^-1 B_g L_g^-T
    // F^-1(kept, g) = -S^-1 B_g C_g^-1 = -Yg L_g^-1.
    out->cross.push_back(-Lg.transpose().solve(Yg.transpose()).transpose());
    // F^-1(g, g) = C_g^-1 + L_g^-T (W_g^T S^-1 W_g) L_g^-1.
    const Eigen::MatrixXd M = W.middleCols(col, n).transpose() * Yg;
    const Eigen::MatrixXd T = Lg.transpose().solve(Lg.transpose().solve(M).transpose());
    const Eigen::MatrixXd Cinv = llt[g].solve(Eigen::MatrixXd::Identity(n, n));
    out->group_block.push_back(Cinv + 0.5 * (T + T.transpose()));
    col += n;
  }
  out->kept_block = std::move(S);
  unscale(d, out);
  out->scale = d;
  out->group_factor = std::move(llt);
  out->kept_by_group = std::move(W);
  return true;
}

// In the scaled terms (C_g = Dg^-1 Cs_g Dg^-1, B_g = Dk^-1 Bs_g Dg^-1, Bs_g = W_g L_g^T):
// d_g = Dg L_g^-T (L_g^-1 Dg g_g - W_g^T Dk^-1 d_a).
Eigen::VectorXd partitioned_solve(const PartitionedInverse& P, const Eigen::VectorXd& g) {
  Eigen::VectorXd d(g.size());
  Eigen::VectorXd da = P.kept_block * g(P.kept);
  for (size_t k = 0; k < P.groups.size(); ++k) da.noalias() += P.cross[k] * g(P.groups[k]);
  d(P.kept) = da;
  const Eigen::VectorXd da_scaled = da.array() / P.scale(P.kept).array();
  int col = 0;
  for (size_t k = 0; k < P.groups.size(); ++k) {
    const int n = static_cast<int>(P.groups[k].size());
    const Eigen::VectorXd dg = P.scale(P.groups[k]);
    const auto Lg = P.group_factor[k].matrixL();
    Eigen::VectorXd v = Lg.solve(Eigen::VectorXd(dg.cwiseProduct(g(P.groups[k]))));
    v.noalias() -= P.kept_by_group.middleCols(col, n).transpose() * da_scaled;
    const Eigen::VectorXd out = dg.cwiseProduct(Eigen::VectorXd(Lg.transpose().solve(v)));
    d(P.groups[k]) = out;
    col += n;
  }
  return d;
}

}  // namespace opmloc
