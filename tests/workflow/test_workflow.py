#!/usr/bin/env python3
# SPDX-License-Identifier: GPL-3.0-or-later
"""Tests of the dataset workflow (workflow/Snakefile, docs/workflow.md), run by CTest:

    test_workflow.py --source SRC --bin BIN CASE      CASE: config | dry_run | tiny_run | slurm

  config    the grid expansion and the config checks of workflow/lib/filogen_dataset.py
  dry_run   `snakemake -n` over the default grid of workflow/config.yaml: the job count per rule,
            the --set values of the runs, and that both profiles parse
  tiny_run  a real 4-sequence dataset (examples/quick.toml, 2 frames, 2 anisotropy ratios x 2
            fluorescence factors):
            outputs, index, voxel size = R * xy in image.h5 and the exported TIFFs, F = 2 about
            twice as bright above the camera offset as F = 1, resume of a finished run
  slurm     the tiny dataset through workflow/profiles/slurm on a single-node Slurm started on
            localhost (tests/workflow/local_slurm.py); label `slow`

Exits 77 (CTest SKIP_RETURN_CODE) with a message when snakemake, or for `slurm` a usable Slurm,
is missing.
"""
from __future__ import annotations

import argparse
import csv
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
import unittest
from pathlib import Path

SKIP = 77
ARGS = None  # the parsed command line


def snakemake_cmd() -> list[str]:
    exe = shutil.which("snakemake")
    if not exe:
        print("SKIP: snakemake is not installed (scripts/install-deps.sh installs it)")
        sys.exit(SKIP)
    return [exe]


def write_config(path: Path, **values) -> Path:
    # JSON is YAML: no yaml module needed here.
    path.write_text(json.dumps(values, indent=2) + "\n")
    return path


def tiny_config(tmp: Path, **extra) -> dict:
    """The tiny dataset: quick.toml, 1 seed, 2 anisotropy ratios (z voxel 0.2 and 0.5 um; the
    preset's own is 1 um), 2 fluorescence factors, 2 frames, one thread per run."""
    cfg = dict(filogen=str(ARGS.bin / "filogen"), output=str(tmp / "dataset"),
               phenotypes=[str(ARGS.source / "examples/quick.toml")], seeds=[3], anisotropy=[1, 2.5],
               fluorescence=[1, 2], frames=2, threads=1, set=["microscope.fft_planning=estimate"],
               resources={"simulate": {"mem_mb": 1500, "runtime": 10}, "export": {"mem_mb": 500, "runtime": 5}})
    cfg.update(extra)
    return cfg


def run_snakemake(tmp: Path, config: dict, *args: str, env=None, timeout=600) -> subprocess.CompletedProcess:
    cfgfile = write_config(tmp / "config.json", **config)
    cmd = snakemake_cmd() + ["--snakefile", str(ARGS.source / "workflow/Snakefile"), "--directory", str(tmp),
                             "--configfile", str(cfgfile), *args]
    r = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=timeout)
    if r.returncode != 0:
        print("$ " + " ".join(cmd), "\n", r.stdout[-6000:], "\n", r.stderr[-6000:], file=sys.stderr)
    return r


def job_counts(text: str) -> dict[str, int]:
    """The 'Job stats' table of snakemake's dry-run output: rule -> count."""
    counts = {}
    table = text[text.index("Job stats:"):]
    for line in table.splitlines()[3:]:
        m = re.match(r"^(\S+)\s+(\d+)\s+\d+\s+\d+\s*$", line)
        if not m:
            break
        counts[m.group(1)] = int(m.group(2))
    return counts


class Config(unittest.TestCase):
    """workflow/lib/filogen_dataset.py without filogen (the preset values come from a stub)."""

    @classmethod
    def setUpClass(cls):
        sys.path.insert(0, str(ARGS.source / "workflow/lib"))
        import filogen_dataset
        cls.ds = filogen_dataset

    def grid(self, **over):
        cfg = dict(filogen=str(ARGS.bin / "filogen"), phenotypes=[str(ARGS.source / "examples/quick.toml")],
                   seeds=[1, 2], anisotropy=[1, 7.5], fluorescence=[0.5, 2])
        cfg.update(over)
        stub = lambda filogen, preset, overrides: self.ds.PresetValues(voxel_size_xy_um=0.126, photons_per_unit=3.0)
        return self.ds.Grid.from_config(cfg, read=stub)

    def test_expands_the_product_with_the_documented_definitions(self):
        g = self.grid()
        self.assertEqual(len(g.sequences), 8)
        s = next(s for s in g.sequences if s.seed == 2 and s.anisotropy == 7.5 and s.fluorescence == 0.5)
        self.assertEqual(s.name, "seed2_aniso7.5_fluo0.5")
        self.assertEqual(s.overrides(), ["run.seed=2", "microscope.voxel_size_z_um=0.945",
                                         "camera.photons_per_unit=1.5"])
        self.assertEqual(g.folder(s), "dataset/quick/seed2_aniso7.5_fluo0.5")

    def test_run_arguments_put_the_grid_after_the_config_overrides(self):
        g = self.grid(frames=3, set=["microscope.psf=gaussian"])
        args = g.run_arguments(g.sequences[0])
        self.assertEqual(args[:4], ["--frames", "3", "--set", "microscope.psf=gaussian"])
        self.assertEqual(args[4:6], ["--set", "run.seed=1"])

    def test_bad_values_are_named(self):
        cases = [
            (dict(seeds=[1, -1]), "config 'seeds': -1 is not allowed: each entry must be an integer >= 0"),
            (dict(seeds=[1, 1]), "config 'seeds': duplicate entries"),
            (dict(anisotropy=[0]), "config 'anisotropy': 0 is not allowed: each entry must be a number > 0"),
            (dict(fluorescence=[]), "config 'fluorescence': expected a non-empty list"),
            (dict(frames=0), "config 'frames': 0 is not allowed"),
            (dict(seeds=[1.5]), "config 'seeds': 1.5 is not allowed"),
            (dict(anisotropy=["inf"]), "config 'anisotropy': 'inf' is not allowed"),
            (dict(delete_module_files="yes"), "config 'delete_module_files': 'yes' is not allowed: true or false"),
            (dict(threads=0), "config 'threads': 0 is not allowed: an integer in [1, 1024]"),
            (dict(seed=[1]), "config: unknown key(s) seed"),
            (dict(phenotypes=["/nonexistent.toml"]), "config 'phenotypes': /nonexistent.toml is not a file"),
            (dict(phenotypes=[str(ARGS.source / "examples/quick.toml")] * 2), "two presets are named 'quick'"),
            (dict(resources={"simulate": {"mem": 1}}), "config 'resources.simulate.mem': unknown"),
            (dict(filogen="/nonexistent/filogen"), "config 'filogen': /nonexistent/filogen is not an executable"),
        ]
        for over, message in cases:
            with self.subTest(over=over):
                with self.assertRaises(self.ds.ConfigError) as cm:
                    self.grid(**over)
                self.assertIn(message, str(cm.exception))

    def test_values_from_snakemake_config_strings(self):
        # `snakemake --config 'seeds=[1, 2]' frames=3 delete_module_files=true` hands over strings.
        g = self.grid(seeds=["1", "2"], anisotropy=["4"], fluorescence=["0.5"], frames="3", threads="1",
                      delete_module_files="true")
        self.assertEqual([s.name for s in g.sequences], ["seed1_aniso4_fluo0.5", "seed2_aniso4_fluo0.5"])
        self.assertEqual((g.frames, g.threads, g.delete_module_files), (3, 1, True))
        self.assertIsNone(self.grid(frames="").frames)
        self.assertEqual(g.finished(g.sequences[0])[-1], "dataset/quick/seed1_aniso4_fluo0.5/module_files_deleted")

    def test_preset_values_come_from_filogen_params(self):
        v = self.ds.read_preset(str(ARGS.bin / "filogen"), str(ARGS.source / "examples/quick.toml"),
                                ["camera.photons_per_unit=5"])
        self.assertEqual(v.voxel_size_xy_um, 0.2)
        self.assertEqual(v.photons_per_unit, 5.0)
        with self.assertRaises(self.ds.ConfigError) as cm:
            self.ds.read_preset(str(ARGS.bin / "filogen"), str(ARGS.source / "examples/quick.toml"), ["camera.x=1"])
        self.assertIn("--set camera.x=1: unknown key [camera] x", str(cm.exception))


class DryRun(unittest.TestCase):
    def test_default_grid(self):
        import_yaml = subprocess.run([sys.executable, "-c", "import yaml"], capture_output=True)
        self.assertEqual(import_yaml.returncode, 0, "python3-yaml (a snakemake dependency) is missing")
        import yaml
        default = yaml.safe_load((ARGS.source / "workflow/config.yaml").read_text())
        with tempfile.TemporaryDirectory(prefix="filogen-wf-dry-") as d:
            tmp = Path(d)
            presets = [str(ARGS.source / p) for p in default["phenotypes"]]
            # The default grid, with the paths made absolute (the defaults are relative to the repository root).
            config = dict(default, filogen=str(ARGS.bin / "filogen"), phenotypes=presets, output=str(tmp / "dataset"))
            r = run_snakemake(tmp, config, "-n", "-p", "--cores", "2")
            self.assertEqual(r.returncode, 0)
            n = len(default["phenotypes"]) * len(default["seeds"]) * len(default["anisotropy"]) * len(default["fluorescence"])
            counts = job_counts(r.stdout)
            print(f"dry run: {n} sequences, jobs {counts}")
            self.assertEqual(counts, {"all": 1, "export": 2 * n, "index": 1, "simulate": n, "total": 3 * n + 2})
            self.assertEqual(n, 54, "the documented default grid (docs/workflow.md) is 2 x 3 x 3 x 3")
            # One run of the grid, with the documented overrides (xy = 0.126 um and 2 photons/unit in the presets).
            m = re.search(r"--preset \S*/overexpressing.toml --run-dir \S*/overexpressing/seed2_aniso8_fluo0.5/run"
                          r" .* -- --set run.seed=2 --set microscope.voxel_size_z_um=1.008 --set camera.photons_per_unit=1 ",
                          r.stdout)
            self.assertIsNotNone(m, "the simulate command of overexpressing/seed2_aniso8_fluo0.5 is not as documented")
            self.assertIn("FILOGEN_THREADS=2 ", r.stdout)
            self.assertIn(f"export {tmp}/dataset/phospho_defective/seed3_aniso2_fluo2/run --format bbbc046", r.stdout)
            # Both profiles parse (a dry run submits nothing).
            for profile in ("local", "slurm"):
                with self.subTest(profile=profile):
                    r = run_snakemake(tmp, config, "-n", "--quiet", "--profile", str(ARGS.source / "workflow/profiles" / profile))
                    self.assertEqual(r.returncode, 0)
                    self.assertEqual(job_counts(r.stdout)["total"], 3 * n + 2)


def check_tiny_dataset(test: unittest.TestCase, tmp: Path) -> None:
    """The outputs of the tiny dataset of tiny_config()."""
    import h5py
    import numpy as np
    import tifffile

    root = tmp / "dataset"
    with open(root / "index.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    test.assertEqual([(r["phenotype"], r["seed"], r["anisotropy"], r["fluorescence"]) for r in rows],
                     [("quick", "3", a, f) for a in ("1", "2.5") for f in ("1", "2")])
    means = {}
    for r in rows:
        seq = root / "quick" / f"seed3_aniso{r['anisotropy']}_fluo{r['fluorescence']}"
        z_um = 0.2 * float(r["anisotropy"])  # R * the xy voxel of quick.toml (0.2 um)
        test.assertEqual(root / r["run"], seq / "run")
        test.assertEqual((root / r["ctc"], root / r["bbbc046"]), (seq / "ctc", seq / "bbbc046"))
        test.assertEqual(r["frames"], "2")
        test.assertEqual(float(r["voxel_size_xy_um"]), 0.2)
        test.assertAlmostEqual(float(r["voxel_size_z_um"]), z_um, places=9)
        test.assertEqual(float(r["photons_per_unit"]), 2.0 * float(r["fluorescence"]))  # quick.toml: 2
        for t in range(2):
            for f in (seq / f"run/images/t{t:03d}.tif", seq / f"run/masks/mask_t{t:03d}.tif",
                      seq / f"ctc/01/t{t:03d}.tif", seq / f"ctc/01_GT/SEG/man_seg{t:03d}.tif",
                      seq / f"bbbc046/img_t{t:03d}.tif", seq / f"bbbc046/mask_t{t:03d}.tif"):
                test.assertTrue(f.is_file(), f)
        test.assertTrue((seq / "ctc/01_GT/TRA/man_track.txt").is_file())
        test.assertTrue((seq / "run.done").is_file())
        # The anisotropy is the voxel size of image.h5 and of the exported TIFFs.
        with h5py.File(seq / "run/steps/0001/image.h5", "r") as h:
            np.testing.assert_allclose(h["/image"].attrs["voxel_size_um"], [z_um, 0.2, 0.2], rtol=1e-6)
            image = h["/image"][...].astype(np.float64)
        for tif in (seq / "ctc/01/t001.tif", seq / "bbbc046/img_t001.tif", seq / "bbbc046/mask_t001.tif"):
            with tifffile.TiffFile(tif) as t:
                test.assertAlmostEqual(float(t.imagej_metadata["spacing"]), z_um, places=6, msg=str(tif))
                num, den = t.pages[0].tags["XResolution"].value  # pixels per micron
                test.assertAlmostEqual(den / num, 0.2, places=6, msg=str(tif))
                test.assertEqual(t.asarray().shape, image.shape, str(tif))
        means[(r["anisotropy"], r["fluorescence"])] = image.mean()
    offset = 100.0  # [camera] offset_adu default (quick.toml keeps it)
    for a in ("1", "2.5"):
        above1, above2 = means[(a, "1")] - offset, means[(a, "2")] - offset
        ratio = above2 / above1
        print(f"tiny run: R = {a}: mean above the offset {above1:.3f} ADU for F = 1, {above2:.3f} ADU for F = 2, "
              f"ratio {ratio:.3f}")
        test.assertGreater(above1, 0.5)
        test.assertTrue(1.8 < ratio < 2.2, f"R = {a}: F = 2 gives {ratio:.3f} times the signal above the offset "
                                           "of F = 1, expected about 2")


class TinyRun(unittest.TestCase):
    def test_tiny_dataset_then_resume(self):
        with tempfile.TemporaryDirectory(prefix="filogen-wf-tiny-") as d:
            tmp = Path(d)
            start = time.monotonic()
            r = run_snakemake(tmp, tiny_config(tmp), "--profile", str(ARGS.source / "workflow/profiles/local"))
            wall = time.monotonic() - start
            print(f"tiny run: {wall:.1f} s wall for 4 sequences (2 frames each) + 8 exports + index, --cores 2")
            self.assertEqual(r.returncode, 0)
            check_tiny_dataset(self, tmp)

            # An interrupted sequence (no run.done, the last module output missing, no index yet) is
            # continued with `filogen resume`: only the missing invocation runs again.
            seq = tmp / "dataset/quick/seed3_aniso2.5_fluo2"
            first_step = (seq / "run/steps/0000/geometry.h5").stat().st_mtime_ns
            for f in (seq / "run.done", seq / "run/steps/0001/image.h5", tmp / "dataset/index.csv"):
                f.unlink()
            r = run_snakemake(tmp, tiny_config(tmp), "--cores", "2")
            self.assertEqual(r.returncode, 0)
            self.assertEqual(json.loads((seq / "run.done").read_text())["how"], "resumed")
            self.assertEqual((seq / "run/steps/0000/geometry.h5").stat().st_mtime_ns, first_step)
            self.assertTrue((seq / "run/steps/0001/image.h5").is_file())
            self.assertIn("filogen resume", (seq / "logs/simulate.log").read_text())
            self.assertIn("1 of 8 module invocations to run", (seq / "logs/simulate.log").read_text())
            check_tiny_dataset(self, tmp)
            r = run_snakemake(tmp, tiny_config(tmp), "-n", "--cores", "2")
            self.assertIn("Nothing to be done", r.stdout + r.stderr)

            # A run folder made by another command or preset content (here: a stand-in for an older
            # grid) is not resumed but replaced by a fresh run (--force).
            stamp = seq / "run.command"
            origin = json.loads(stamp.read_text())
            self.assertEqual(set(origin), {"command", "preset_sha256", "filogen_version"})
            origin["command"] += ["--set", "camera.offset_adu=200"]
            stamp.write_text(json.dumps(origin))
            for f in (seq / "run.done", tmp / "dataset/index.csv"):
                f.unlink()
            r = run_snakemake(tmp, tiny_config(tmp), "--cores", "2")
            self.assertEqual(r.returncode, 0)
            self.assertEqual(json.loads((seq / "run.done").read_text())["how"], "fresh")
            self.assertNotEqual((seq / "run/steps/0000/geometry.h5").stat().st_mtime_ns, first_step)
            check_tiny_dataset(self, tmp)

            # delete_module_files: the per-step module files and the caches go, nothing is simulated
            # again, the images, masks, exports and index stay.
            done_before = (seq / "run.done").stat().st_mtime_ns
            r = run_snakemake(tmp, tiny_config(tmp, delete_module_files=True), "--cores", "2")
            self.assertEqual(r.returncode, 0)
            self.assertEqual((seq / "run.done").stat().st_mtime_ns, done_before)
            runs = list((tmp / "dataset/quick").glob("*/run"))
            self.assertEqual(len(runs), 4)
            for run in runs:
                self.assertEqual(sorted(p.name for p in (run / "steps/0001").glob("*.h5")), ["image.h5"])
                deleted = (run.parent / "module_files_deleted").read_text().splitlines()
                self.assertEqual(len([d for d in deleted if "/steps/" in d]), 6)
                self.assertTrue(any("/cache/" in d for d in deleted))  # the PSF and kernel caches
                self.assertEqual(list((run / "cache").iterdir()), [])
            check_tiny_dataset(self, tmp)


class Slurm(unittest.TestCase):
    def test_tiny_dataset_on_local_slurm(self):
        sys.path.insert(0, str(Path(__file__).parent))
        from local_slurm import LocalSlurm, Unavailable

        snakemake_cmd()
        with tempfile.TemporaryDirectory(prefix="filogen-wf-slurm-") as d:
            tmp = Path(d)
            try:
                cluster = LocalSlurm(tmp / "slurm")
                env = cluster.__enter__()
            except Unavailable as e:
                # sys.exit here would be an error of the test (unittest catches SystemExit):
                # skipped, and main() exits with SKIP when every test of the case was.
                self.skipTest(f"no single-node Slurm on localhost: {e}")
            try:
                start = time.monotonic()
                r = run_snakemake(tmp, tiny_config(tmp), "--profile", str(ARGS.source / "workflow/profiles/slurm"),
                                  "--jobs", "4", "--latency-wait", "5", env=env, timeout=900)
                print(f"slurm run: {time.monotonic() - start:.1f} s wall")
                if r.returncode != 0:
                    print(cluster.log_tail(), file=sys.stderr)
                self.assertEqual(r.returncode, 0)
                self.assertIn("Submitted job", r.stdout + r.stderr)
                logs = list((tmp / ".snakemake/slurm_logs").rglob("*.log"))
                self.assertEqual(len(logs), 12, logs)  # 4 simulate + 8 export jobs went through sbatch
                check_tiny_dataset(self, tmp)
            finally:
                cluster.__exit__(None, None, None)


def main() -> int:
    global ARGS
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--source", type=Path, required=True, help="repository root")
    ap.add_argument("--bin", type=Path, required=True, help="folder of the filogen executables")
    ap.add_argument("case", choices=["config", "dry_run", "tiny_run", "slurm"])
    ARGS = ap.parse_args()
    ARGS.source, ARGS.bin = ARGS.source.absolute(), ARGS.bin.absolute()
    if ARGS.case != "config":
        snakemake_cmd()
    case = {"config": Config, "dry_run": DryRun, "tiny_run": TinyRun, "slurm": Slurm}[ARGS.case]
    result = unittest.TextTestRunner(verbosity=2, stream=sys.stdout).run(
        unittest.defaultTestLoader.loadTestsFromTestCase(case))
    if result.wasSuccessful() and result.testsRun > 0 and len(result.skipped) == result.testsRun:
        for _, reason in result.skipped:
            print(f"SKIP: {reason}")
        return SKIP
    return 0 if result.wasSuccessful() else 1


if __name__ == "__main__":
    sys.exit(main())
