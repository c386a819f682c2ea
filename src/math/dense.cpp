#include "math/dense.h"

#include <vector>

extern "C" {
void dpotrf_(const char* uplo, const int* n, double* a, const int* lda, int* info);
void dpocon_(const char* uplo, const int* n, const double* a, const int* lda, const double* anorm, double* rcond,
             double* work, int* iwork, int* info);
void dpotri_(const char* uplo, const int* n, double* a, const int* lda, int* info);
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

}  // namespace opmloc
