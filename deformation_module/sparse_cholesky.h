// SPDX-License-Identifier: GPL-3.0-or-later
// Sparse Cholesky factorization of the implicit-Euler matrices (paper Eqs. 3, 5) with CHOLMOD.
// The symbolic analysis (fill-reducing ordering, elimination tree) is computed once and reused
// for every numeric factorization while the sparsity pattern stays the same.
#pragma once
#include <Eigen/Core>
#include <Eigen/SparseCore>
#include <filesystem>
#include <memory>
#include <string>

namespace filogen::deformation {

class SparseCholesky {
 public:
  enum class Kind {
    /// Supernodal LLᵀ with CHOLMOD's fill-reducing ordering (the cell body).
    body,
    /// A beam tree numbered leaves-first (children before parents), which factorizes without
    /// fill in the given order: LLᵀ over its 6×6 node blocks when every block column has at most
    /// one block below its diagonal (the parent's), ~3× faster than CHOLMOD on the presets' trees;
    /// any other pattern by CHOLMOD's simplicial LDLᵀ in the given (natural) order.
    tree,
  };
  explicit SparseCholesky(Kind kind);
  ~SparseCholesky();
  SparseCholesky(SparseCholesky&&) noexcept;
  SparseCholesky& operator=(SparseCholesky&&) noexcept;

  /// Factorizes the symmetric positive definite A (full or lower storage; the lower triangle is
  /// read). Analyzes the pattern on the first call and whenever it changed. Throws
  /// Error(numerical) naming `what` when A is not positive definite.
  void factorize(const Eigen::SparseMatrix<double>& A, const std::string& what);
  Eigen::VectorXd solve(const Eigen::VectorXd& b) const;
  Eigen::MatrixXd solve(const Eigen::MatrixXd& B) const;

  /// The numeric factor (body kind: CHOLMOD's supernodal LLᵀ) as the bytes of a file tagged with
  /// `key`, which another process can load() instead of factorizing the same matrix (write them
  /// with write_file_atomically). Throws std::logic_error before factorize() or for the tree kind.
  std::string saved_bytes(const std::string& key) const;
  /// Reads a factor file of saved_bytes() for `key` as the factorization of a `rows` × `rows` matrix;
  /// false, and nothing changed, when the file is absent, damaged, or of another key or size.
  /// The solves are then bit-identical to those after factorize() in the process that saved it;
  /// a later factorize() analyzes its matrix afresh.
  bool load(const std::filesystem::path& file, const std::string& key, Eigen::Index rows);

  int analyses() const;
  int factorizations() const;
  /// Non-zeros of the factor L (fill diagnostics).
  long factor_nonzeros() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace filogen::deformation
