// SPDX-License-Identifier: GPL-3.0-or-later
#include "deformation_module/sparse_cholesky.h"

#include <Eigen/CholmodSupport>
#include <Eigen/Cholesky>

#include <cstring>
#include <filesystem>
#include <memory>
#include <optional>
#include <utility>
#include <vector>

#include "common/error.h"
#include "common/mapped_file.h"

// CHOLMOD's BLAS and OpenMP threads are set to one: on the matrices here (a few thousand DoF,
// many solves per factorization) their spinning threads cost 3× more wall time on a 2-core
// machine than they save (measured on the overexpressing preset's step). The build links
// OpenBLAS's single-threaded library (cmake/FindCHOLMOD.cmake), which starts no threads; with a
// threaded one, these calls come too late to stop its server threads, which start when the
// program loads. Weak symbols, so any BLAS / OpenMP runtime works.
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

/// Eigen's CHOLMOD wrapper with access to its factor, to save and restore it.
class CholmodWithFactor : public Eigen::CholmodDecomposition<Eigen::SparseMatrix<double>, Eigen::Lower> {
 public:
  CholmodWithFactor() = default;
  CholmodWithFactor(const CholmodWithFactor&) = delete;
  CholmodWithFactor& operator=(const CholmodWithFactor&) = delete;
  ~CholmodWithFactor() { release_values(); }  // before the base class frees the factor
  const cholmod_factor* factor() const { return m_cholmodFactor; }
  /// Takes ownership of a complete numeric factor `L`, as if factorize() had made it. Its values
  /// L->x may point into `values` (a mapping of a saved factor, read only by the solves), which
  /// is then kept until release_values().
  void adopt(cholmod_factor* L, std::shared_ptr<const void> values = nullptr) {
    release_values();
    if (m_cholmodFactor) cholmod_free_factor(&m_cholmodFactor, &cholmod());
    m_cholmodFactor = L;
    values_ = std::move(values);
    m_isInitialized = true;
    m_info = Eigen::Success;
    m_analysisIsOk = true;
    m_factorizationIsOk = true;
  }
  /// Before CHOLMOD frees or refactorizes the factor: values in a mapping are detached from it
  /// (CHOLMOD must neither free nor write them) and unmapped. The factor cannot solve until the
  /// next analysis and factorization.
  void release_values() {
    if (!values_) return;
    if (m_cholmodFactor) m_cholmodFactor->x = nullptr;  // cholmod_free ignores a null block
    values_.reset();
  }

 private:
  std::shared_ptr<const void> values_;
};

/// The block LLᵀ of a matrix of 6×6 blocks in which every block column has at most one block
/// below its diagonal block (a beam tree with 6 DoF per node, numbered leaves-first: that block is
/// the coupling to the node's parent), which factorizes without fill: A = L Lᵀ with diagonal
/// blocks C_j (lower Cholesky factors of the Schur complements D_j) and one block
/// L_j = A_pj C_j⁻ᵀ below each, p = parent(j); D_p = A_pp − Σ_{children j} L_j L_jᵀ. About 600
/// flops per node: for the phospho-defective trees (~135 DoF) 10–12 µs against CHOLMOD's 31 µs,
/// whose per-call work dominates matrices this small.
struct BlockTree {
  using Block = Eigen::Matrix<double, 6, 6>;
  std::vector<int> parent;  // per block; -1 for a root
  // Where the analysed pattern's lower-triangle entries go: value index → slot, slot 36·j + 6·c + r
  // of diagonal block j (column c, row r), 36·(N + j) + 6·c + r of the block below it.
  std::vector<std::int32_t> value_index, slot;
  std::vector<Block> C, L;  // the factor
  long nonzeros = 0;        // of L (= the pattern's lower triangle: no fill)

  /// The block structure of A's pattern; false when it is not such a tree.
  bool analyze(const Eigen::SparseMatrix<double>& A) {
    const Eigen::Index n = A.outerSize();
    if (n == 0 || n % 6 != 0 || A.rows() != n) return false;
    const auto blocks = static_cast<int>(n / 6);
    parent.assign(static_cast<std::size_t>(blocks), -1);
    value_index.clear();
    slot.clear();
    for (Eigen::Index c = 0; c < n; ++c) {
      const int j = static_cast<int>(c / 6);
      for (Eigen::SparseMatrix<double>::InnerIterator it(A, c); it; ++it) {
        const Eigen::Index r = it.row();
        if (r < c) continue;  // the upper triangle of full storage
        const int bj = static_cast<int>(r / 6);
        int base;
        if (bj == j) {
          base = 36 * j;
        } else {
          if (parent[static_cast<std::size_t>(j)] >= 0 && parent[static_cast<std::size_t>(j)] != bj) return false;
          parent[static_cast<std::size_t>(j)] = bj;
          base = 36 * (blocks + j);
        }
        value_index.push_back(static_cast<std::int32_t>(&it.value() - A.valuePtr()));
        slot.push_back(base + 6 * static_cast<int>(c % 6) + static_cast<int>(r % 6));
      }
    }
    C.assign(static_cast<std::size_t>(blocks), Block::Zero());
    L.assign(static_cast<std::size_t>(blocks), Block::Zero());
    nonzeros = static_cast<long>(slot.size());
    return true;
  }

  /// Factorizes A (the analysed pattern); false when it is not positive definite.
  bool factorize(const Eigen::SparseMatrix<double>& A) {
    const std::size_t blocks = parent.size();
    work.assign(2 * blocks, Block::Zero());  // diagonal blocks (lower parts), then the ones below
    const double* values = A.valuePtr();
    double* to = work.front().data();
    for (std::size_t k = 0; k < slot.size(); ++k) to[slot[k]] = values[value_index[k]];
    for (std::size_t j = 0; j < blocks; ++j) {
      const Eigen::LLT<Eigen::Ref<Block>> llt(work[j]);  // in place, from the lower triangle
      if (llt.info() != Eigen::Success) return false;
      C[j] = work[j].triangularView<Eigen::Lower>();
      const int p = parent[j];
      if (p < 0) continue;
      L[j] = work[blocks + j];  // A_pj C_j⁻ᵀ: solve L C_jᵀ = A_pj
      C[j].triangularView<Eigen::Lower>().transpose().solveInPlace<Eigen::OnTheRight>(L[j]);
      work[static_cast<std::size_t>(p)].noalias() -= L[j] * L[j].transpose();
    }
    return true;
  }

  /// Solves A X = B in place (B: n × k, or a vector).
  template <class Rhs>
  void solve_in_place(Rhs& X) const {
    const auto blocks = static_cast<Eigen::Index>(parent.size());
    for (Eigen::Index j = 0; j < blocks; ++j) {  // L Y = B, children first
      auto xj = X.template middleRows<6>(6 * j);
      C[static_cast<std::size_t>(j)].template triangularView<Eigen::Lower>().solveInPlace(xj);
      if (const int p = parent[static_cast<std::size_t>(j)]; p >= 0)
        X.template middleRows<6>(6 * p).noalias() -= L[static_cast<std::size_t>(j)] * xj;
    }
    for (Eigen::Index j = blocks - 1; j >= 0; --j) {  // Lᵀ X = Y, parents first
      auto xj = X.template middleRows<6>(6 * j);
      if (const int p = parent[static_cast<std::size_t>(j)]; p >= 0)
        xj.noalias() -= L[static_cast<std::size_t>(j)].transpose() * X.template middleRows<6>(6 * p);
      C[static_cast<std::size_t>(j)].transpose().template triangularView<Eigen::Upper>().solveInPlace(xj);
    }
  }

 private:
  std::vector<Block> work;
};

struct SparseCholesky::Impl {
  Kind kind;
  CholmodWithFactor solver;
  std::vector<int> outer, inner;  // the analysed pattern
  int analyses = 0, factorizations = 0;
  /// Kind::tree whose pattern is a block tree: factorized by it, not by CHOLMOD.
  std::optional<BlockTree> tree;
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
  // A loaded factor does not name its pattern (outer is empty): it is analysed afresh, which
  // frees it, so its mapped values are detached first.
  s.solver.release_values();
  const bool same = static_cast<int>(s.outer.size()) == n + 1 &&
                    std::equal(s.outer.begin(), s.outer.end(), A.outerIndexPtr()) &&
                    static_cast<long>(s.inner.size()) == A.nonZeros() &&
                    std::equal(s.inner.begin(), s.inner.end(), A.innerIndexPtr());
  if (!same) {
    if (!A.isCompressed()) throw Error(ExitCode::internal, "SparseCholesky: matrix must be compressed");
    s.tree.reset();
    if (s.kind == Kind::tree) {
      BlockTree tree;
      if (tree.analyze(A)) s.tree = std::move(tree);
    }
    if (!s.tree) s.solver.analyzePattern(A);
    s.outer.assign(A.outerIndexPtr(), A.outerIndexPtr() + n + 1);
    s.inner.assign(A.innerIndexPtr(), A.innerIndexPtr() + A.nonZeros());
    ++s.analyses;
  }
  ++s.factorizations;
  if (s.tree) {
    if (!s.tree->factorize(A))
      throw Error(ExitCode::numerical, what + ": the implicit-Euler matrix is not positive definite");
    return;
  }
  s.solver.factorize(A);
  if (s.solver.info() != Eigen::Success)
    throw Error(ExitCode::numerical, what + ": the implicit-Euler matrix is not positive definite (CHOLMOD " +
                                         "status " + std::to_string(s.solver.cholmod().status) + ")");
}

namespace {
// The file: magic, key, header words, the integer arrays, zero padding to a multiple of 8
// bytes, the values L->x (so that a mapping of the file holds them aligned).
constexpr char kFactorMagic[8] = {'F', 'G', 'C', 'H', 'O', 'L', '0', '2'};
constexpr std::size_t kFactorKeyBytes = 64;
constexpr std::size_t kHeaderWords = 10;
constexpr std::size_t aligned_to_double(std::size_t bytes) { return (bytes + sizeof(double) - 1) / sizeof(double) * sizeof(double); }

template <class T>
void append_array(std::string& out, const void* data, std::size_t count) {
  out.append(static_cast<const char*>(data), count * sizeof(T));
}
}  // namespace

std::string SparseCholesky::saved_bytes(const std::string& key) const {
  const cholmod_factor* L = impl_->solver.factor();
  if (impl_->kind != Kind::body || !L || !L->is_super || L->xtype != CHOLMOD_REAL || L->itype != CHOLMOD_INT ||
      key.size() != kFactorKeyBytes)
    throw std::logic_error("SparseCholesky::saved_bytes: no supernodal real factor to save, or a key that is not 64 hex digits");
  std::string out(kFactorMagic, sizeof(kFactorMagic));
  out += key;
  const std::uint64_t header[] = {L->n, L->minor, L->nsuper, L->ssize, L->xsize, L->maxcsize, L->maxesize,
                                  static_cast<std::uint64_t>(L->ordering), static_cast<std::uint64_t>(L->is_ll),
                                  static_cast<std::uint64_t>(L->is_monotonic)};
  append_array<std::uint64_t>(out, header, std::size(header));
  append_array<int>(out, L->Perm, L->n);
  append_array<int>(out, L->ColCount, L->n);
  append_array<int>(out, L->super, L->nsuper + 1);
  append_array<int>(out, L->pi, L->nsuper + 1);
  append_array<int>(out, L->px, L->nsuper + 1);
  append_array<int>(out, L->s, L->ssize);
  out.resize(aligned_to_double(out.size()), '\0');
  append_array<double>(out, L->x, L->xsize);
  return out;
}

bool SparseCholesky::load(const std::filesystem::path& file, const std::string& key, Eigen::Index rows) {
  Impl& s = *impl_;
  if (s.kind != Kind::body || key.size() != kFactorKeyBytes) return false;
  // The file is mapped, not read: the values (6 MB for the presets' bodies) stay in the page
  // cache and the solves read them there. Measured per phospho-defective frame (~35 ms): reading
  // them into the factor's own memory took 0.7-1.3 ms, mapping takes 0.4 ms (3.8 ms against
  // 0.4 ms without the malloc tunables of common/huge_pages.h, which every module sets).
  std::optional<MappedRegion> mapped = map_file_region(file);
  if (!mapped) return false;
  const auto* at = reinterpret_cast<const char*>(mapped->data);
  const std::size_t file_bytes = mapped->bytes;
  const std::size_t head_bytes = sizeof(kFactorMagic) + kFactorKeyBytes + kHeaderWords * sizeof(std::uint64_t);
  if (file_bytes < head_bytes || std::memcmp(at, kFactorMagic, sizeof(kFactorMagic)) != 0 ||
      std::memcmp(at + sizeof(kFactorMagic), key.data(), kFactorKeyBytes) != 0)
    return false;
  std::uint64_t h[kHeaderWords];
  std::memcpy(h, at + sizeof(kFactorMagic) + kFactorKeyBytes, sizeof(h));
  const std::uint64_t n = h[0], nsuper = h[2], ssize = h[3], xsize = h[4];
  if (n != static_cast<std::uint64_t>(rows) || h[1] != n || h[8] != 1 || nsuper == 0 || nsuper > n) return false;
  const std::uint64_t values_at = aligned_to_double(head_bytes + sizeof(int) * (2 * n + 3 * (nsuper + 1) + ssize));
  if (file_bytes != values_at + sizeof(double) * xsize) return false;
  cholmod_common& c = s.solver.cholmod();
  cholmod_factor* L = cholmod_allocate_factor(n, &c);  // Perm and ColCount of size n
  if (!L) return false;
  L->nsuper = nsuper;
  L->ssize = ssize;
  L->xsize = xsize;
  L->maxcsize = h[5];
  L->maxesize = h[6];
  L->ordering = static_cast<int>(h[7]);
  L->is_ll = 1;
  L->is_super = 1;
  L->is_monotonic = static_cast<int>(h[9]);
  L->xtype = CHOLMOD_REAL;
  L->minor = n;
  L->super = cholmod_malloc(nsuper + 1, sizeof(int), &c);
  L->pi = cholmod_malloc(nsuper + 1, sizeof(int), &c);
  L->px = cholmod_malloc(nsuper + 1, sizeof(int), &c);
  L->s = cholmod_malloc(ssize, sizeof(int), &c);
  if (!L->super || !L->pi || !L->px || !L->s) {
    cholmod_free_factor(&L, &c);
    return false;
  }
  const char* from = at + head_bytes;
  auto take = [&](void* to, std::size_t count) {
    std::memcpy(to, from, count * sizeof(int));
    from += count * sizeof(int);
  };
  take(L->Perm, n);
  take(L->ColCount, n);
  take(L->super, nsuper + 1);
  take(L->pi, nsuper + 1);
  take(L->px, nsuper + 1);
  take(L->s, ssize);
  L->x = const_cast<char*>(at + values_at);  // read only: CHOLMOD's solves do not write L
  s.solver.adopt(L, std::move(mapped->mapping));
  s.outer.clear();  // the pattern is not known: a later factorize() analyzes its matrix
  s.inner.clear();
  return true;
}

Eigen::VectorXd SparseCholesky::solve(const Eigen::VectorXd& b) const {
  if (!impl_->tree) return impl_->solver.solve(b);
  Eigen::VectorXd x = b;
  impl_->tree->solve_in_place(x);
  return x;
}
Eigen::MatrixXd SparseCholesky::solve(const Eigen::MatrixXd& B) const {
  if (!impl_->tree) return impl_->solver.solve(B);
  Eigen::MatrixXd X = B;
  impl_->tree->solve_in_place(X);
  return X;
}
int SparseCholesky::analyses() const { return impl_->analyses; }
int SparseCholesky::factorizations() const { return impl_->factorizations; }
long SparseCholesky::factor_nonzeros() const {
  if (impl_->tree) return impl_->tree->nonzeros;
  const cholmod_common& c = const_cast<Impl&>(*impl_).solver.cholmod();
  return static_cast<long>(c.lnz);
}

}  // namespace filogen::deformation
