# The dataset grid of workflow/Snakefile (docs/workflow.md). Relative paths are relative to the
# folder snakemake runs in (the repository root in the examples). Override any key on the command
# line, e.g.  snakemake --config frames=3 'seeds=[1]'  or with  --configfile my-grid.yaml.

# The filogen executable (its modules are found next to it).
filogen: build/bin/filogen

# Output root: DATASET/index.csv and DATASET/PHENOTYPE/seedS_anisoR_fluoF/{run,ctc,bbbc046}/.
output: dataset

# Phenotypes: preset parameter files; the file name (without .toml) names the phenotype.
phenotypes:
  - examples/overexpressing.toml
  - examples/phospho_defective.toml

# Run seeds (--set run.seed=S): one independent cell per seed.
seeds: [1, 2, 3]

# Anisotropy ratios R = axial / lateral output voxel size:
# --set microscope.voxel_size_z_um=R*xy, with xy the preset's microscope.voxel_size_xy_um
# (0.126 um in both presets, whose own z spacing of 1 um is R = 7.94): 0.252, 0.504, 1.008 um.
anisotropy: [2, 4, 8]

# Fluorescence factors F: --set camera.photons_per_unit=F*p, with p the preset's value;
# the mean signal above the camera offset scales by F, its shot noise by sqrt(F).
fluorescence: [0.5, 1, 2]

# Frames per sequence (--frames N); null: the presets' own T_lim (30 frames). Small for trials.
frames: null

# Threads of one simulation (FILOGEN_THREADS; the job's `threads:` for Snakemake and Slurm).
threads: 2

# Extra --set SECTION.KEY=VALUE overrides applied to every run before the grid's own, e.g.
# ["microscope.psf=gaussian"] for a faster microscope.
set: []

# true: once a sequence is exported, delete its per-step geometry.h5, deformation.h5 and
# texture.h5 and its cache/ (about 0.2 GB of a 30-frame preset sequence). Images, masks, tracks and
# exports stay, but the run can then no longer be resumed, rerun or exported again
# (docs/workflow.md, "Size").
delete_module_files: false

# Per-job requests (Snakemake resources; the Slurm profile passes them to sbatch):
# mem_mb in MiB, runtime in minutes. simulate: one whole sequence; export: one export of it.
resources:
  simulate: {mem_mb: 2000, runtime: 60}
  export: {mem_mb: 2000, runtime: 30}
