"""A tiny campaign folder for the figure and notebook tests (a few seconds on one CPU core).

Laid out as ``shrinkwarp sweep`` names its jobs (``NAME_adhesionA_radiusR_sFIRST.h5``): two
adhesions at R = 5 and 6, and R = 8 at the reference adhesion split into two jobs (so that the
pooling of a grid point's jobs is exercised), one statistics file made by ``shrinkwarp analyze``
beside its run file, and percolation runs at R = 8 and 12 as the reference system.
"""

from pathlib import Path

from shrinkwarp import cli

# (adhesion, radius, first_sample, samples): fast rate and an early stop, for pictures only; delta
# 0.5 and gamma 0.1 (fewer steps than the defaults, and the system these sizes were chosen on)
SIMULATIONS = [(0.08, 5, 0, 3), (0.08, 6, 0, 3), (0.08, 8, 0, 2), (0.08, 8, 2, 2), (1.0, 5, 0, 3), (1.0, 6, 0, 3)]
PERCOLATION = [(8, 6), (12, 6)]


def job_name(adhesion, radius, first, name="tiny"):
    return f"{name}_adhesion{adhesion:g}_radius{radius:g}_s{first:05d}"


def make_tiny_campaign(root) -> Path:
    """Write the tiny campaign into ``root`` (created) and return it."""
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    for adhesion, radius, first, samples in SIMULATIONS:
        out = root / f"{job_name(adhesion, radius, first)}.h5"
        assert cli.main(["run", "--radius", str(radius), "--samples", str(samples), "--first-sample", str(first),
                         "--adhesion", str(adhesion), "--rate", "2e-4", "--d-max", "0.35", "--disorder", "0.5",
                         "--damping", "0.1", "--snapshot-damages", "0.1,0.2", "--quiet", "--no-plot", "-o", str(out)]) == 0
    for radius, samples in PERCOLATION:
        out = root / f"perc_radius{radius}.h5"
        assert cli.main(["percolate", "--radius", str(radius), "--samples", str(samples), "--quiet",
                         "--disorder", "0.5", "-o", str(out)]) == 0
    # one grid point already analysed beside its run file, as `shrinkwarp analyze` leaves it
    run = root / f"{job_name(0.08, 5, 0)}.h5"
    assert cli.main(["analyze", str(run), "--step", "0.005", "--bootstrap", "10", "--no-plot",
                     "--pm-damages", "0.15,0.25,0.34"]) == 0
    return root
