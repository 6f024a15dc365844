// SPDX-License-Identifier: GPL-3.0-or-later
#include "deformation_module/sparse_cholesky.h"

#include <Eigen/CholmodSupport>
#include <vector>

#include "common/error.h"

// CHOLMOD's BLAS (OpenBLAS) and OpenMP threads are set to one: on the matrices here (a few
// thousand DoF, many solves per factorization) their spinning threads cost 3× more wall time on a
// 2-core machine than they save (measured on the overexpressing preset's step). Weak symbols, so
// any BLAS / OpenMP runtime works.
extern "C" void openblas_set_num_threads(int) __attribute__((weak));
extern "C" void omp_set_num_threads(int) __attribute__((weak));

namespace filogen::deformation {
namespace {
void single_threaded_dense_kernels() {
  static const bool once = [] {
    if (openblas_set_num_threads) openblas_set_num_threads(1);
    if (omp_set_num_threads) omp_set_num_threads(1);
    return true;
  }();
  (void)once;
}
}  // namespace

struct SparseCholesky::Impl {
  Kind kind;
  Eigen::CholmodDecomposition<Eigen::SparseMatrix<double>, Eigen::Lower> solver;
  std::vector<int> outer, inner;  // the analysed pattern
  int analyses = 0, factorizations = 0;
};

SparseCholesky::SparseCholesky(Kind kind) : impl_(std::make_unique<Impl>()) {
  single_threaded_dense_kernels();
  impl_->kind = kind;
  cholmod_common& c = impl_->solver.cholmod();
  if (kind == Kind::tree) {
    impl_->solver.setMode(Eigen::CholmodLDLt);
    c.nmethods = 1;
    c.method[0].ordering = CHOLMOD_NATURAL;
    c.postorder = 0;
  } else {
    impl_->solver.setMode(Eigen::CholmodSupernodalLLt);
  }
}
SparseCholesky::~SparseCholesky() = default;
SparseCholesky::SparseCholesky(SparseCholesky&&) noexcept = default;
SparseCholesky& SparseCholesky::operator=(SparseCholesky&&) noexcept = default;

void SparseCholesky::factorize(const Eigen::SparseMatrix<double>& A, const std::string& what) {
  Impl& s = *impl_;
  const int n = static_cast<int>(A.outerSize());
  const bool same = static_cast<int>(s.outer.size()) == n + 1 &&
                    std::equal(s.outer.begin(), s.outer.end(), A.outerIndexPtr()) &&
                    static_cast<long>(s.inner.size()) == A.nonZeros() &&
                    std::equal(s.inner.begin(), s.inner.end(), A.innerIndexPtr());
  if (!same) {
    if (!A.isCompressed()) throw Error(ExitCode::internal, "SparseCholesky: matrix must be compressed");
    s.solver.analyzePattern(A);
    s.outer.assign(A.outerIndexPtr(), A.outerIndexPtr() + n + 1);
    s.inner.assign(A.innerIndexPtr(), A.innerIndexPtr() + A.nonZeros());
    ++s.analyses;
  }
  s.solver.factorize(A);
  ++s.factorizations;
  if (s.solver.info() != Eigen::Success)
    throw Error(ExitCode::numerical, what + ": the implicit-Euler matrix is not positive definite (CHOLMOD " +
                                         "status " + std::to_string(s.solver.cholmod().status) + ")");
}

Eigen::VectorXd SparseCholesky::solve(const Eigen::VectorXd& b) const { return impl_->solver.solve(b); }
Eigen::MatrixXd SparseCholesky::solve(const Eigen::MatrixXd& B) const { return impl_->solver.solve(B); }
int SparseCholesky::analyses() const { return impl_->analyses; }
int SparseCholesky::factorizations() const { return impl_->factorizations; }
long SparseCholesky::factor_nonzeros() const {
  const cholmod_common& c = const_cast<Impl&>(*impl_).solver.cholmod();
  return static_cast<long>(c.lnz);
}

}  // namespace filogen::deformation
