// SPDX-License-Identifier: GPL-3.0-or-later
#include "deformation_module/sparse_cholesky.h"

#include <Eigen/CholmodSupport>
#include <fcntl.h>
#include <sys/mman.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cstring>
#include <filesystem>
#include <memory>
#include <utility>
#include <vector>

#include "common/atomic_file.h"
#include "common/error.h"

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

/// A read-only private mapping of the whole of `file`, its pages populated, unmapped when the last
/// owner lets go (as common/h5.cpp maps datasets); null when the file cannot be opened or mapped.
/// `bytes` gets its size.
std::shared_ptr<const char> map_whole_file(const std::filesystem::path& file, std::size_t& bytes) {
  const int fd = ::open(file.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) return nullptr;
  struct stat st {};
  void* base = MAP_FAILED;
  if (::fstat(fd, &st) == 0 && st.st_size > 0)
    base = ::mmap(nullptr, static_cast<std::size_t>(st.st_size), PROT_READ, MAP_PRIVATE | MAP_POPULATE, fd, 0);
  ::close(fd);
  if (base == MAP_FAILED) return nullptr;
  bytes = static_cast<std::size_t>(st.st_size);
  return std::shared_ptr<const char>(static_cast<const char*>(base),
                                     [length = bytes](const char* p) { ::munmap(const_cast<char*>(p), length); });
}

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
  void adopt(cholmod_factor* L, std::shared_ptr<const char> values = nullptr) {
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
  std::shared_ptr<const char> values_;
};

struct SparseCholesky::Impl {
  Kind kind;
  CholmodWithFactor solver;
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
  // A loaded factor does not name its pattern (outer is empty): it is analysed afresh, which
  // frees it, so its mapped values are detached first.
  s.solver.release_values();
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

void SparseCholesky::save(const std::filesystem::path& file, const std::string& key) const {
  const cholmod_factor* L = impl_->solver.factor();
  if (impl_->kind != Kind::body || !L || !L->is_super || L->xtype != CHOLMOD_REAL || L->itype != CHOLMOD_INT ||
      key.size() != kFactorKeyBytes)
    throw std::logic_error("SparseCholesky::save: no supernodal real factor to save, or a key that is not 64 hex digits");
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
  write_file_atomically(file, out);
}

bool SparseCholesky::load(const std::filesystem::path& file, const std::string& key, Eigen::Index rows) {
  Impl& s = *impl_;
  if (s.kind != Kind::body || key.size() != kFactorKeyBytes) return false;
  // The file is mapped, not read: the values (6 MB for the presets' bodies) stay in the page
  // cache and the solves read them there. Measured per phospho-defective frame (~35 ms): reading
  // them into the factor's own memory took 0.7-1.3 ms, mapping takes 0.4 ms (3.8 ms against
  // 0.4 ms without the malloc tunables of common/huge_pages.h, which every module sets).
  std::size_t file_bytes = 0;
  std::shared_ptr<const char> mapped = map_whole_file(file, file_bytes);
  if (!mapped) return false;
  const char* at = mapped.get();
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
  s.solver.adopt(L, std::move(mapped));
  s.outer.clear();  // the pattern is not known: a later factorize() analyzes its matrix
  s.inner.clear();
  return true;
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
