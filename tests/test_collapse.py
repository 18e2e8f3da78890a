"""`shrinkwarp collapse` end to end on small percolation ensembles."""

import json

import pytest

from shrinkwarp import cli


@pytest.fixture(scope="module")
def stats_files(tmp_path_factory):
    root = tmp_path_factory.mktemp("collapse")
    paths = []
    for radius in (8, 12, 16):
        run = root / f"perc{radius}.h5"
        stats = root / f"perc{radius}_stats.h5"
        assert cli.main(["percolate", "--radius", str(radius), "--samples", "30", "--quiet", "-o", str(run)]) == 0
        assert cli.main(["analyze", str(run), "-o", str(stats), "--step", "0.005", "--bootstrap", "10", "--no-plot"]) == 0
        paths.append(stats)
    return paths


def test_collapse_table_json_and_picture(stats_files, tmp_path, capsys):
    out = tmp_path / "collapse.json"
    assert cli.main(["collapse", *map(str, stats_files), "--bootstrap", "2", "-o", str(out)]) == 0
    text = capsys.readouterr().out
    for word in ("order collapse", "susceptibility collapse", "joint collapse", "d_c(inf)", "exact 2D percolation"):
        assert word in text
    result = json.loads(out.read_text())
    joint = result["fits"]["joint"]["params"]
    assert set(joint) == {"d_c", "inv_nu", "beta_nu", "gamma_nu"}
    assert 0.55 < joint["d_c"] < 0.75  # percolation of the cell graph: about 2/3
    assert 0.3 < joint["inv_nu"] < 1.5 and 1.0 < joint["gamma_nu"] < 2.5
    assert set(result["bootstrap"]["joint"]) >= {"d_c", "nu", "beta", "gamma"}
    assert result["dc_shift"] is not None
    assert out.with_suffix(".png").stat().st_size > 10_000


def test_collapse_rejects_one_radius(stats_files, capsys):
    assert cli.main(["collapse", str(stats_files[0]), str(stats_files[0])]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "different radii" in err


def test_collapse_rejects_a_run_file(tmp_path, capsys):
    run = tmp_path / "run.h5"
    assert cli.main(["percolate", "--radius", "4", "--samples", "2", "--quiet", "-o", str(run)]) == 0
    assert cli.main(["collapse", str(run), str(run)]) == 2
    assert "not a shrinkwarp statistics file" in capsys.readouterr().err
