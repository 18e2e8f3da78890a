"""``shrinkwarp sweep --serial``: a campaign run in this process, where Dask is not installed."""

import json
import sys

from shrinkwarp import cli
from shrinkwarp.sweep import expand_jobs, is_complete, load_campaign

CAMPAIGN = """
[campaign]
name = "t"
output_dir = "out"
samples = 4
samples_per_job = 2

[base]
rate = 1e-4
d_max = 0.25
chunk_steps = 50

[grid]
radius = [5, 6]
"""


def test_serial_sweep_without_dask(tmp_path, capsys, monkeypatch):
    """--serial runs the jobs one after another with Dask unimportable: the job files, a rerun
    that does nothing, and stale files refused as the Dask path refuses them."""
    monkeypatch.setitem(sys.modules, "distributed", None)  # import distributed now raises
    campaign = tmp_path / "campaign.toml"
    campaign.write_text(CAMPAIGN)
    # the options of the Dask path are refused beside --serial, before any job is looked at
    assert cli.main(["sweep", str(campaign), "--serial", "--workers", "2"]) == 2
    assert "--serial" in capsys.readouterr().err
    jobs = expand_jobs(load_campaign(campaign), root=campaign.parent)
    record = tmp_path / "record.json"
    assert cli.main(["sweep", str(campaign), "--serial", "--quiet", "--jobs", "t_radius5_*", "--record", str(record)]) == 0
    assert capsys.readouterr().out.strip().endswith("2 jobs: 2 ran\nwrote " + str(record))
    timing = json.loads(record.read_text())["timing"]
    assert list(timing["per_worker"]) == ["main"] and timing["per_worker"]["main"]["jobs"] == 2
    assert 0 < timing["mean_busy_fraction"] <= 1 and timing["cell_steps"] > 0
    assert [is_complete(j.path) for j in jobs] == [True, True, False, False]
    assert cli.main(["sweep", str(campaign), "--serial", "--quiet", "--jobs", "t_radius5_*"]) == 0
    assert capsys.readouterr().out.strip().endswith("2 jobs: 2 skipped")
    campaign.write_text(CAMPAIGN.replace("d_max = 0.25", "d_max = 0.3"))
    assert cli.main(["sweep", str(campaign), "--serial", "--quiet"]) == 2
    assert "move them away" in capsys.readouterr().err and not jobs[2].path.exists()
