"""scripts/campaign_slice.sh: a slice of a campaign, and what leaves the machine, on the CPU."""

import os
import subprocess
import sys
import tarfile
from pathlib import Path

import numpy as np

from shrinkwarp import cli
from shrinkwarp.analysis.stats import read_stats

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "campaign_slice.sh"
CAMPAIGN = """
[campaign]
name = "tiny"
output_dir = "out"
samples = 4
samples_per_job = 2

[base]
device = "cpu"
radius = 5
rate = 1e-3
d_max = 0.4

[grid]
adhesion = [0.08, 5.0]
"""


def test_slice_packs_job_statistics_lean_runs_and_figures(tmp_path):
    campaign = tmp_path / "tiny.toml"
    campaign.write_text(CAMPAIGN)
    out = tmp_path / "back"
    env = {**os.environ, "PYTHON": sys.executable, "FINGERPRINT_ARGS": "--radii 5 --samples 2"}
    env.pop("FIGURES_LIMIT_S", None)
    done = subprocess.run(["bash", str(SCRIPT), str(campaign), "tiny_adhesion0.08_*", "300", str(out)],
                          env={**env, "FIGURES_LIMIT_S": "300"}, capture_output=True, text=True, cwd=tmp_path)
    assert done.returncode == 0, done.stdout + done.stderr
    assert "2 new lean file(s)" in done.stdout and "figures: exit 0" in done.stdout
    # what comes back: the two jobs' statistics, the pooled point, and the lean runs in parts
    names = []
    for packed in ("jobs.tgz", "figures.tgz"):
        with tarfile.open(out / packed) as tar:
            names += tar.getnames()
            tar.extractall(tmp_path / "unpacked", filter="data")
    assert {"jobs/tiny_adhesion0.08_s00000_stats.h5", "jobs/tiny_adhesion0.08_s00002_stats.h5",
            "lattice_fingerprints.json"} <= set(names)
    assert any(n.startswith("figures/stats/") and n.endswith("_stats.h5") for n in names)
    parts = sorted(out.glob("lean.tar.part.*"))
    assert parts
    lean = tmp_path / "lean.tar"
    lean.write_bytes(b"".join(p.read_bytes() for p in parts))
    with tarfile.open(lean) as tar:
        tar.extractall(tmp_path / "unpacked", filter="data")
    # the lean runs of the two jobs, analysed together here, give the statistics the machine made
    # from the run files (figures/stats), p(m) included
    leans = sorted((tmp_path / "unpacked" / "lean").glob("*.h5"))
    assert [p.name for p in leans] == ["tiny_adhesion0.08_s00000.h5", "tiny_adhesion0.08_s00002.h5"]
    here = tmp_path / "here_stats.h5"
    assert cli.main(["analyze", *map(str, leans), "-o", str(here), "--no-plot"]) == 0
    there = read_stats(next((tmp_path / "unpacked" / "figures" / "stats").glob("*_stats.h5")))
    mine = read_stats(here)
    np.testing.assert_array_equal(mine["per_realisation"]["m_av"], there["per_realisation"]["m_av"])
    np.testing.assert_array_equal(mine["critical"]["boot_d_c"], there["critical"]["boot_d_c"])
    assert len(mine["distributions"]) == len(there["distributions"]) > 0
    # run again: nothing left to run, nothing new to pack; the 5.0 jobs were not in the slice; and
    # no figures unless FIGURES_LIMIT_S asks for them
    again = subprocess.run(["bash", str(SCRIPT), str(campaign), "tiny_adhesion0.08_*", "300", str(tmp_path / "b2")],
                           env=env, capture_output=True, text=True, cwd=tmp_path)
    assert again.returncode == 0 and "0 new lean file(s)" in again.stdout
    assert "figures: skipped" in again.stdout and not (tmp_path / "b2" / "figures.tgz").exists()
    assert (tmp_path / "b2" / "jobs.tgz").is_file()
    for value in ("", "0", "2m", "150 "):  # whole seconds only; anything else is said, not half-run
        other = subprocess.run(["bash", str(SCRIPT), str(campaign), "tiny_adhesion0.08_*", "300", str(tmp_path / "b3")],
                               env={**env, "FIGURES_LIMIT_S": value}, capture_output=True, text=True, cwd=tmp_path)
        assert other.returncode == 0 and "figures: skipped" in other.stdout, value
        assert ("must be whole seconds" in other.stderr) == (value not in ("", "0")), value
        assert not (tmp_path / "b3" / "figures.tgz").exists()
    assert not list((tmp_path / "b2").glob("lean.tar.part.*"))
    # what a call packed is not packed again, even with jobs/ and lean/ emptied; a job whose
    # packing did not finish (no shipped/ mark) is, with the statistics and lean file it lacks
    import shutil

    for made in ("jobs", "lean"):
        shutil.rmtree(tmp_path / "out" / made)
    (tmp_path / "out" / "shipped" / "tiny_adhesion0.08_s00002").unlink()
    third = subprocess.run(["bash", str(SCRIPT), str(campaign), "tiny_adhesion0.08_*", "300", str(tmp_path / "b4")],
                           env=env, capture_output=True, text=True, cwd=tmp_path)
    assert third.returncode == 0 and "1 new lean file(s)" in third.stdout
    assert sorted(p.name for p in (tmp_path / "out" / "jobs").iterdir()) == ["tiny_adhesion0.08_s00002_stats.h5"]
    lean4 = b"".join(p.read_bytes() for p in sorted((tmp_path / "b4").glob("lean.tar.part.*")))
    (tmp_path / "lean4.tar").write_bytes(lean4)
    with tarfile.open(tmp_path / "lean4.tar") as tar:
        assert tar.getnames() == ["lean/tiny_adhesion0.08_s00002.h5"]
    # a job run again under its name (its run file newer than its mark) is packed again, with new
    # statistics; one whose statistics cannot be made is not packed, and says so
    import time

    run = tmp_path / "out" / "tiny_adhesion0.08_s00000.h5"
    earlier = time.time() - 100  # its mark from before the new run file
    os.utime(tmp_path / "out" / "shipped" / "tiny_adhesion0.08_s00000", (earlier, earlier))
    os.utime(run)
    later = run.stat().st_mtime
    failing = tmp_path / "python_without_analyze"
    failing.write_text(f'#!/bin/sh\ncase "$*" in *" analyze "*) exit 1;; esac\nexec {sys.executable} "$@"\n')
    failing.chmod(0o755)
    fourth = subprocess.run(["bash", str(SCRIPT), str(campaign), "tiny_adhesion0.08_*", "300", str(tmp_path / "b5")],
                            env={**env, "PYTHON": str(failing)}, capture_output=True, text=True, cwd=tmp_path)
    assert fourth.returncode == 0 and "0 new lean file(s)" in fourth.stdout
    assert "tiny_adhesion0.08_s00000: its statistics or lean file could not be made" in fourth.stderr
    assert not list((tmp_path / "b5").glob("lean.*.part.*"))
    fifth = subprocess.run(["bash", str(SCRIPT), str(campaign), "tiny_adhesion0.08_*", "300", str(tmp_path / "b6")],
                           env=env, capture_output=True, text=True, cwd=tmp_path)
    assert fifth.returncode == 0 and "1 new lean file(s)" in fifth.stdout
    assert (tmp_path / "out" / "jobs" / "tiny_adhesion0.08_s00000_stats.h5").stat().st_mtime > later
    assert [p.name for p in (tmp_path / "b6").glob("lean.*.part.*")] == ["lean.tar.part.00"]
    assert not list((tmp_path / "out").glob("tiny_adhesion5_*.h5"))
    bad = subprocess.run(["bash", str(SCRIPT), str(campaign)], env=env, capture_output=True, text=True)
    assert bad.returncode == 2 and "usage" in bad.stderr


def test_slice_packs_no_more_than_the_limit(tmp_path):
    """PACK_LIMIT_KB: the lean files go in order while their tar fits; the rest wait, unmarked, for
    the next call; a file larger than the limit by itself says so; a bad limit is said and replaced."""
    campaign = tmp_path / "tiny.toml"
    campaign.write_text(CAMPAIGN)
    env = {**os.environ, "PYTHON": sys.executable, "FINGERPRINT_ARGS": "--radii 5 --samples 1"}
    env.pop("FIGURES_LIMIT_S", None)

    def slice_(out, limit):
        return subprocess.run(["bash", str(SCRIPT), str(campaign), "tiny_adhesion0.08_*", "300", str(tmp_path / out)],
                              env={**env, "PACK_LIMIT_KB": limit}, capture_output=True, text=True, cwd=tmp_path)

    first = slice_("b1", "1")  # nothing fits in 1 KiB
    assert first.returncode == 0, first.stdout + first.stderr
    assert "2 lean file(s) wait for the next call (PACK_LIMIT_KB=1)" in first.stdout
    assert first.stderr.count("by itself: not packed") == 2
    assert not list((tmp_path / "b1").glob("lean.*")) and not list((tmp_path / "out" / "shipped").iterdir())
    leans = sorted((tmp_path / "out" / "lean").glob("*.h5"))
    sizes = [(p.stat().st_size + 511) // 512 * 512 + 512 for p in leans]
    room = (10240 + sizes[0] + sizes[1] // 2) // 1024  # the first fits, the second does not
    second = slice_("b2", str(room))
    assert second.returncode == 0 and "1 lean file(s) wait for the next call" in second.stdout
    assert "by itself" not in second.stderr
    tar = tmp_path / "lean2.tar"
    tar.write_bytes(b"".join(p.read_bytes() for p in sorted((tmp_path / "b2").glob("lean.tar.part.*"))))
    with tarfile.open(tar) as t:
        assert t.getnames() == [f"lean/{leans[0].name}"]
    assert [p.name for p in (tmp_path / "out" / "shipped").iterdir()] == [leans[0].stem]
    third = slice_("b3", "2m")  # not a number: said, and the default used
    assert third.returncode == 0 and "must be a whole number of KiB" in third.stderr
    assert "1 new lean file(s)" in third.stdout and "wait for the next call" not in third.stdout
    tar.write_bytes(b"".join(p.read_bytes() for p in sorted((tmp_path / "b3").glob("lean.tar.part.*"))))
    with tarfile.open(tar) as t:
        assert t.getnames() == [f"lean/{leans[1].name}"]
