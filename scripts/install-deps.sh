#!/usr/bin/env bash
# Installs every Debian package that filogen's build, tests and tools need.
# Idempotent: packages already present are left as they are. Run as root on Debian 12.
set -euo pipefail

packages=(
  # toolchain
  build-essential cmake pkg-config git
  # numerics and I/O libraries (DESIGN.md, "Dependencies")
  libeigen3-dev            # dense/sparse linear algebra
  libsuitesparse-dev       # CHOLMOD sparse Cholesky / LDL^T
  libopenblas-dev          # optimized BLAS for CHOLMOD's supernodal factorization (~6x)
  libopenblas-serial-dev   # ... its single-threaded build, the one linked (cmake/FindCHOLMOD.cmake)
  libfftw3-dev             # FFTW3 incl. single precision and threads
  libhdf5-dev              # HDF5 C library (serial)
  libcgal-dev libgmp-dev libmpfr-dev libboost-dev   # CGAL Mesh_3, AABB trees
  libtiff-dev              # TIFF images (ImageJ hyperstacks)
  libpng-dev zlib1g-dev    # PNG previews; zlib also deflates the HDF5 images' chunks (common/h5.cpp)
  libdeflate-dev           # inflates the HDF5 images' chunks when they are read (common/h5.cpp)
  # small header-only helpers
  libtomlplusplus-dev      # TOML parameter files
  libcli11-dev             # command-line parsing
  nlohmann-json3-dev       # manifest.json
  libfmt-dev               # string formatting (libstdc++ 12 has no <format>)
  # tests and benchmarks
  libgtest-dev libgmock-dev libbenchmark-dev
  hdf5-tools               # h5dump/h5ls, used to inspect outputs
  python3 python3-numpy python3-h5py python3-tifffile   # read-back checks in tests
  # dataset generation at scale: workflow/Snakefile (docs/workflow.md); Debian 12 ships 7.21,
  # whose generic cluster submission workflow/profiles/slurm uses. tests/workflow runs it.
  snakemake
)

source "$(dirname "$0")/apt-install.sh"
apt_install install-deps "${packages[@]}"
