#include "nn/gemm.h"

#include <cblas.h>
#include <omp.h>

#include <cstdlib>

#include "nn/error.h"

namespace diva::nn {

namespace {
void check_dims(int64_t M, int64_t N, int64_t K) {
  DIVA_CHECK(M >= 0 && N >= 0 && K >= 0, "gemm: negative size M=", M, " N=", N, " K=", K);
  DIVA_CHECK(M < (int64_t(1) << 31) && N < (int64_t(1) << 31) && K < (int64_t(1) << 31),
             "gemm: size beyond 32-bit BLAS M=", M, " N=", N, " K=", K);
}
}  // namespace

void gemm(bool ta, bool tb, int64_t M, int64_t N, int64_t K, float alpha, const float* A,
          int64_t lda, const float* B, int64_t ldb, float beta, float* C, int64_t ldc) {
  check_dims(M, N, K);
  if (M == 0 || N == 0) return;
  cblas_sgemm(CblasRowMajor, ta ? CblasTrans : CblasNoTrans, tb ? CblasTrans : CblasNoTrans,
              int(M), int(N), int(K), alpha, A, int(lda), B, int(ldb), beta, C, int(ldc));
}

void gemm(bool ta, bool tb, int64_t M, int64_t N, int64_t K, double alpha, const double* A,
          int64_t lda, const double* B, int64_t ldb, double beta, double* C, int64_t ldc) {
  check_dims(M, N, K);
  if (M == 0 || N == 0) return;
  cblas_dgemm(CblasRowMajor, ta ? CblasTrans : CblasNoTrans, tb ? CblasTrans : CblasNoTrans,
              int(M), int(N), int(K), alpha, A, int(lda), B, int(ldb), beta, C, int(ldc));
}

void set_num_threads(int n) {
  if (n <= 0) return;
  omp_set_num_threads(n);
  openblas_set_num_threads(n);
}

int num_threads() { return omp_get_max_threads(); }

std::string blas_info() {
  std::string s = openblas_get_config();
  s += ", core ";
  s += openblas_get_corename();
  s += ", " + std::to_string(openblas_get_num_threads()) + " threads";
  if (const char* ct = std::getenv("OPENBLAS_CORETYPE")) {
    s += " (OPENBLAS_CORETYPE=";
    s += ct;
    s += " set in the environment";
    if (__builtin_cpu_supports("avx512f")) s += "; this CPU has AVX-512, unset it for full speed";
    s += ")";
  }
  return s;
}

}  // namespace diva::nn
