"""Smoke tests of the scripts at tiny size."""

import json
import runpy
import sys
from pathlib import Path

SCRIPTS = Path(__file__).resolve().parents[1] / "scripts"


def _run(script, argv, capsys, monkeypatch):
    monkeypatch.setattr(sys, "argv", [str(script), *argv])
    try:
        runpy.run_path(str(script), run_name="__main__")
    except SystemExit as exc:
        assert exc.code in (0, None)
    return capsys.readouterr().out


def test_bench_script(capsys, monkeypatch, tmp_path):
    out = tmp_path / "b.json"
    _run(SCRIPTS / "bench.py", ["--radius", "4", "--samples", "2", "--device", "cpu", "--steps", "20",
                                "--contact-max-registers", "64", "-o", str(out)], capsys, monkeypatch)
    result = json.loads(out.read_text())
    assert result["phases"]["intact"]["cell_steps_per_second"] > 0
    assert result["phases"]["cracked"]["damage"] >= 0.2
    assert result["copy_bandwidth"] > 0 and result["bytes_per_step_model"]["per_cell_step"] > 100
    # a register cap is recorded as asked, and as not applied: it is a CUDA option
    assert result["contact_forces_max_registers"] == 64 and result["step_cells_max_registers"] is None
    assert result["register_caps_applied"] is False
    assert result["contact_outlines"] == "shrunk"  # the package default, recorded
    assert result["c_dt"] == 0.1  # pinned, not the package default: the states of earlier benches


def test_bench_compares_the_contact_screen(capsys, monkeypatch, tmp_path):
    out = tmp_path / "b.json"
    _run(SCRIPTS / "bench.py", ["--radius", "4", "--samples", "2", "--device", "cpu", "--steps", "20",
                                "--compare-screen", "-o", str(out)], capsys, monkeypatch)
    result = json.loads(out.read_text())
    plain, screened = result["phases"]["cracked_without_screen"], result["phases"]["cracked"]
    assert plain["steps"] == 20 and plain["cell_steps_per_second"] > 0
    assert plain["start_damage"] == screened["start_damage"] >= 0.2  # from the same state ...
    assert plain["damage"] == screened["damage"] and result["screen_states_equal"] is True  # ... to the same bits
    assert result["contact_candidates_cracked_without_screen"] == result["contact_candidates_cracked"]
    assert "contact_screen" in result["kernel_ms_per_step_cracked"]
    assert "contact_screen" not in result["kernel_ms_per_step_cracked_without_screen"]
    assert result["compare_screen"] is True


def test_contact_census(capsys, monkeypatch, tmp_path):
    out = tmp_path / "c.json"
    # rest outlines: at this size the shrunk ones may leave no pair overlapping
    text = _run(SCRIPTS / "contact_census.py", ["--radius", "8", "--damages", "0.2,0.3", "--relax", "50",
                                                "--outlines", "rest", "-o", str(out)], capsys, monkeypatch)
    rows = json.loads(out.read_text())["rows"]
    assert [r["damage"] >= d for r, d in zip(rows, (0.2, 0.3))] == [True, True]
    for r in rows:  # (the script itself checks that the kept pairs include every overlapping one)
        assert 0 < r["overlapping"] <= r["kept"] < r["candidates"] <= r["broken"] < r["beams"]
    assert text.count("candidates") == 2


def test_bench_refuses_bad_register_caps(capsys):
    import pytest

    from shrinkwarp import bench

    with pytest.raises(SystemExit) as exc:
        bench.main(["--device", "cpu", "--contact-max-registers", "300"])
    assert exc.value.code == 2 and "--contact-max-registers must be an integer in [16, 255]" in capsys.readouterr().err
    with pytest.raises(ValueError, match="max_registers must be"):  # before any lattice is built
        bench.run_benchmark(device="cpu", max_registers=8)


def test_bench_reference_script(capsys, monkeypatch):
    text = _run(SCRIPTS / "bench_reference.py", ["--radius", "4", "--repeats", "1", "--broken", "0.2"], capsys, monkeypatch)
    result = json.loads(text)
    assert result["cells"] > 20 and result["cell_steps_per_second"] > 0


def test_compare_stats_same_and_different(tmp_path):
    from shrinkwarp import cli
    from shrinkwarp.analysis.compare import compare_stats

    stats = {}
    for name, radius in (("a", 10), ("b", 10), ("c", 20)):
        run = tmp_path / f"{name}.h5"
        seed = "1" if name != "b" else "2"
        assert cli.main(["percolate", "--radius", str(radius), "--samples", "20", "--seed", seed, "--quiet",
                         "-o", str(run)]) == 0
        stats[name] = tmp_path / f"{name}_stats.h5"
        assert cli.main(["analyze", str(run), "-o", str(stats[name]), "--step", "0.005", "--bootstrap", "20",
                         "--no-plot"]) == 0
    same = compare_stats(stats["a"], stats["b"])  # same system, other realisations
    other = compare_stats(stats["a"], stats["c"])  # other size: M_av differs far beyond the errors
    assert same["m_av"]["within_2"] > 0.8
    assert other["m_av"]["max_z"] > 3 * same["m_av"]["max_z"]
    assert not same["paired"] and "paired_z" not in same["d_c"]  # other seeds: a pooled test
    assert same["m_av"]["p_value"] > 0.01 and other["m_av"]["p_value"] < 0.01
    itself = compare_stats(stats["a"], stats["a"])
    assert itself["paired"] and itself["m_av"]["p_value"] == 1.0 and itself["d_c"]["paired_err"] == 0
    assert itself["d_c"]["difference"] == 0


def test_validation_catalogue_damage_ranges_and_shared_references():
    studies_of = runpy.run_path(str(SCRIPTS / "validate.py"))["studies"]
    catalogue = studies_of((1e-3, 0.08, 5.0))
    by_name = {c.name: c for cases in catalogue.values() for c in cases}
    # weak adhesion stops early, strong adhesion goes on past bond percolation (d_c = 0.66)
    assert by_name["a0p001_rate1e-05"].overrides["d_max"] == 0.3
    assert by_name["a5_rate8e-05"].overrides["d_max"] == 0.8
    assert "d_max" not in by_name["a0p08_rate1e-05"].overrides
    # every reference named exists
    assert all(c.reference in by_name for c in by_name.values() if c.reference)
    # the slowest rate is compared with its neighbour, not with the reference 1e-5
    slowest = by_name["a0p08_rate2p5e-06"]
    assert slowest.overrides["rate"] == 2.5e-6 and slowest.reference == "a0p08_rate5e-06"
    # one --d-max for all
    fixed = runpy.run_path(str(SCRIPTS / "validate.py"))["studies"]((1e-3, 5.0), 0.5)
    assert {c.overrides["d_max"] for cases in fixed.values() for c in cases} == {0.5}
    # one --damping for all; the damping study halves and doubles it
    damped = runpy.run_path(str(SCRIPTS / "validate.py"))["studies"]((0.08,), None, 0.4)
    assert {c.overrides["damping"] for c in damped["rate"]} == {0.4}
    assert sorted(c.overrides["damping"] for c in damped["damping"]) == [0.2, 0.4, 0.8]
    # one --eps-max for all (the package default's is not written into the overrides)
    limited = runpy.run_path(str(SCRIPTS / "validate.py"))["studies"]((1e-3, 0.08), None, None, None, 0.1)
    assert {c.overrides["eps_max"] for cases in limited.values() for c in cases} == {0.1}
    assert not any("eps_max" in c.overrides for c in by_name.values())
    # the time step: the others of 0.05, 0.1, 0.2, 0.3 than the cases' own (--c-dt, or the default)
    from shrinkwarp.params import Params

    dt_cases = {c.name: c for c in studies_of((0.08,))["dt"]}
    assert Params().c_dt == 0.2 and "c_dt" not in dt_cases["a0p08_rate1e-05"].overrides
    assert {n: c.overrides.get("c_dt") for n, c in dt_cases.items() if c.reference} == {
        "a0p08_rate1e-05_cdt0p05": 0.05, "a0p08_rate1e-05_cdt0p1": 0.1, "a0p08_rate1e-05_cdt0p3": 0.3}
    pinned = studies_of((0.08,), None, None, None, None, 0.1)
    assert sorted(c.name for c in pinned["dt"]) == ["a0p08_rate1e-05", "a0p08_rate1e-05_cdt0p05",
                                                    "a0p08_rate1e-05_cdt0p2", "a0p08_rate1e-05_cdt0p3"]
    assert {c.overrides["c_dt"] for c in pinned["rate"]} == {0.1}
    # the ladder: factors of 2 around the studies' gamma, each case against its neighbour towards it
    run = runpy.run_path(str(SCRIPTS / "validate.py"))["studies"]
    ladder = {c.name: c for c in run((0.08,), None, 1.6)["damping-ladder"]}
    assert ladder["a0p08_rate1e-05_damp0p05"].reference == "a0p08_rate1e-05_damp0p1"
    assert ladder["a0p08_rate1e-05_damp3p2"].reference == "a0p08_rate1e-05"
    assert ladder["a0p08_rate1e-05"].reference is None and len(ladder) == 7
    default = {c.name: c for c in catalogue["damping-ladder"]}  # around the package default, 0.1
    assert default["a0p08_rate1e-05_damp0p05"].reference == "a0p08_rate1e-05"
    assert default["a0p08_rate1e-05_damp0p4"].reference == "a0p08_rate1e-05_damp0p2"
    assert "a0p08_rate1e-05_damp0p1" not in default and len(default) == 7
    # contact outlines: the package default (shrunk) unless --outlines pins them; the outlines study
    # runs the other one, and the quasi-static case (rest outlines only) is compared with a rest case
    for outlines, other in ((None, "rest"), ("shrunk", "rest"), ("rest", "shrunk")):
        cat = run((0.08,), None, None, outlines)
        cases = {c.name: c for c in cat["outlines"] + cat["quasistatic"]}
        variant = cases[f"a0p08_rate1e-05_{other}"]
        assert variant.overrides["contact_outlines"] == other and variant.reference == "a0p08_rate1e-05"
        assert cases["a0p08_rate1e-05"].overrides.get("contact_outlines") == outlines
        qs = cases["a0p08_quasistatic"]
        assert qs.overrides["contact_outlines"] == "rest"
        assert qs.reference == ("a0p08_rate1e-05" if outlines == "rest" else "a0p08_rate1e-05_rest")


def test_validation_refuses_results_of_other_parameters(tmp_path, capsys):
    import pytest

    from shrinkwarp.params import Params

    main = runpy.run_path(str(SCRIPTS / "validate.py"))["main"]
    argv = ["dt", "--radius", "15", "--samples", "8", "--device", "cpu", "--adhesions", "0.08",
            "--out", str(tmp_path / "out"), "--work", str(tmp_path / "work"), "--cases", "a0p08_rate1e-05"]
    import h5py

    (tmp_path / "out").mkdir()
    stats = tmp_path / "out" / "a0p08_rate1e-05_stats.h5"
    made = Params(radius=15, samples=8, d_max=0.3, snapshot_damages=()).to_dict()

    def write_stats_file(params):  # a stand-in: validate.py reads only the parameters of the run
        with h5py.File(stats, "w") as f:
            f.attrs["params_json"] = json.dumps(params)

    write_stats_file(made)
    # a statistics file without its summary line (killed between the two): not done, runs again
    assert main(argv[:-2] + ["--cases", "a0p08_rate1e-05", "--d-max", "0.3", "--budget", "0"]) == 0
    assert "a0p08_rate1e-05 and later cases not started" in capsys.readouterr().err
    row = {"case": "a0p08_rate1e-05", "params": made}
    (tmp_path / "out" / "summary.jsonl").write_text(json.dumps(row) + "\n")
    with pytest.raises(SystemExit) as info:
        main(argv)
    assert info.value.code == 2 and "d_max 0.3 there, 0.4 here" in capsys.readouterr().err
    assert main(argv[:-2] + ["--cases", "a0p08_rate1e-05", "--d-max", "0.3"]) == 0  # the same parameters: reused
    # the line agrees but the statistics file was made with other parameters: refused as well
    write_stats_file({**made, "rate": 2e-5})
    with pytest.raises(SystemExit) as info:
        main(argv[:-2] + ["--cases", "a0p08_rate1e-05", "--d-max", "0.3"])
    assert info.value.code == 2 and "rate 2e-05 there, 1e-05 here" in capsys.readouterr().err
    # a folder made with rest outlines (lines without the field, from before it existed): refused
    # under the shrunk default, with the flag that goes on with it named; accepted with that flag
    old = {k: v for k, v in made.items() if k != "contact_outlines"}
    write_stats_file(old)
    (tmp_path / "out" / "summary.jsonl").write_text(json.dumps({**row, "params": old}) + "\n")
    with pytest.raises(SystemExit) as info:
        main(argv[:-2] + ["--cases", "a0p08_rate1e-05", "--d-max", "0.3"])
    err = capsys.readouterr().err
    assert info.value.code == 2 and "a0p08_rate1e-05: contact_outlines 'rest'" in err and "--outlines rest" in err
    assert main(argv[:-2] + ["--cases", "a0p08_rate1e-05", "--d-max", "0.3", "--outlines", "rest"]) == 0
    (tmp_path / "out" / "summary.jsonl").write_text(json.dumps(row) + "\n")
    write_stats_file(made)
    with pytest.raises(SystemExit) as info:
        main(argv[:-1] + ["*nothing*"])
    assert info.value.code == 2 and "matches --cases" in capsys.readouterr().err
    # WORK stays, empty: another process started in the same directory may be writing there
    assert (tmp_path / "work").is_dir() and not any((tmp_path / "work").iterdir())


def test_validation_refuses_new_cases_in_a_folder_of_other_outlines_or_damping(tmp_path, capsys):
    """Names encode neither the contact outlines nor gamma: a new case added to a folder whose
    cases ran with others would be compared with references it does not share them with."""
    import pytest

    from shrinkwarp.params import Params

    main = runpy.run_path(str(SCRIPTS / "validate.py"))["main"]
    out = tmp_path / "out"
    out.mkdir()
    old = {k: v for k, v in Params(radius=15, samples=8, snapshot_damages=()).to_dict().items()
           if k != "contact_outlines"}  # a rest reference, from before the field existed
    rows = [{"case": "a0p08_rate1e-05", "params": old},
            {"case": "a0p08_rate1e-05_shrunk", "params": {**old, "contact_outlines": "shrunk"}},
            {"case": "a0p08_quasistatic", "params": {**old, "contact_outlines": "rest"}},
            {"case": "a0p08_rate1e-05_damp0p2", "params": {**old, "damping": 0.2}}]
    (out / "summary.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    argv = ["rate", "--radius", "15", "--samples", "8", "--device", "cpu", "--adhesions", "0.08", "--out", str(out),
            "--work", str(tmp_path / "work"), "--cases", "a0p08_rate2e-05", "--budget", "0"]
    with pytest.raises(SystemExit) as info:
        main(argv)
    err = capsys.readouterr().err.strip().splitlines()[-1]  # the error, after the usage
    assert info.value.code == 2 and "a0p08_rate1e-05: contact_outlines 'rest'" in err and "--outlines rest" in err
    assert "_shrunk:" not in err and "quasistatic" not in err and "damp0p2: damping" not in err  # the cases that vary them
    assert main(argv + ["--outlines", "rest"]) == 0
    with pytest.raises(SystemExit) as info:
        main(argv + ["--outlines", "rest", "--damping", "0.4"])
    assert info.value.code == 2 and "a0p08_rate1e-05: damping 0.1" in capsys.readouterr().err
    with pytest.raises(SystemExit) as info:  # every case shares the shrinkage limit: none varies it
        main(argv + ["--outlines", "rest", "--eps-max", "0.1"])
    err = capsys.readouterr().err
    assert info.value.code == 2 and "a0p08_rate1e-05_shrunk: eps_max 0.3" in err and "--eps-max" in err
    for bad, why in (("1.5", "(0, 1)"), ("0", "(0, 1)")):
        with pytest.raises(SystemExit) as info:
            main(argv + ["--outlines", "rest", "--eps-max", bad])
        assert info.value.code == 2 and why in capsys.readouterr().err
    with pytest.raises(SystemExit) as info:  # the quasi-static solver takes at most 0.5
        main(["quasistatic"] + argv[1:-4] + ["--budget", "0", "--eps-max", "0.7"])
    assert info.value.code == 2 and "at most 0.5" in capsys.readouterr().err
    # no study (e.g. --report alone) adds no case: nothing to refuse
    assert main(["--out", str(out), "--work", str(tmp_path / "work"), "--eps-max", "0.1"]) == 0


def test_validation_refuses_new_cases_in_a_folder_of_another_time_step(tmp_path, capsys):
    """The folders made before c_dt 0.2 became the default hold c_dt 0.1 cases: a new case there
    is refused, with the flag that goes on with them named, except beside the dt study's own
    variants and the quasi-static cases (which take no time step)."""
    import pytest

    from shrinkwarp.params import Params

    main = runpy.run_path(str(SCRIPTS / "validate.py"))["main"]
    out = tmp_path / "out"
    out.mkdir()
    old = Params(radius=15, samples=8, snapshot_damages=(), c_dt=0.1).to_dict()
    rows = [{"case": "a0p08_rate1e-05", "params": old},
            {"case": "a0p08_rate1e-05_cdt0p3", "params": {**old, "c_dt": 0.3}},
            {"case": "a0p08_quasistatic", "params": {**old, "contact_outlines": "rest"}}]
    (out / "summary.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    argv = ["rate", "--radius", "15", "--samples", "8", "--device", "cpu", "--adhesions", "0.08", "--out", str(out),
            "--work", str(tmp_path / "work"), "--cases", "a0p08_rate2e-05", "--budget", "0"]
    with pytest.raises(SystemExit) as info:
        main(argv)
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert info.value.code == 2 and "a0p08_rate1e-05: c_dt 0.1" in err and "--c-dt 0.1" in err
    assert "cdt0p3:" not in err and "quasistatic" not in err
    assert main(argv + ["--c-dt", "0.1"]) == 0
    with pytest.raises(SystemExit) as info:
        main(argv + ["--c-dt", "0.4"])  # the bound of Params
    assert info.value.code == 2 and "--c-dt" in capsys.readouterr().err
    # a c_dt of 0.15 is not the old default: no hint to go on with --c-dt 0.1
    rows[0]["params"] = {**old, "c_dt": 0.15}
    (out / "summary.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    with pytest.raises(SystemExit) as info:
        main(argv)
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert "a0p08_rate1e-05: c_dt 0.15" in err and "--c-dt 0.1 (" not in err


def test_validation_reuses_a_quasistatic_case_of_another_time_step(tmp_path, capsys):
    """A finished quasi-static case takes no time step, rate or damping: made beside c_dt 0.1
    cases, it is done, not stale, under the default c_dt (its line and its statistics file)."""
    import h5py
    import pytest

    from shrinkwarp.params import Params
    from shrinkwarp.quasistatic import SOLVER_VERSION

    main = runpy.run_path(str(SCRIPTS / "validate.py"))["main"]
    out = tmp_path / "out"
    out.mkdir()
    made = Params(radius=15, samples=8, snapshot_damages=(), c_dt=0.1, contact_outlines="rest").to_dict()
    row = {"case": "a0p08_quasistatic", "params": made, "solver_version": SOLVER_VERSION}
    (out / "summary.jsonl").write_text(json.dumps(row) + "\n")
    with h5py.File(out / "a0p08_quasistatic_stats.h5", "w") as f:
        f.attrs["params_json"] = json.dumps(made)
    argv = ["quasistatic", "--radius", "15", "--samples", "8", "--device", "cpu", "--adhesions", "0.08",
            "--out", str(out), "--work", str(tmp_path / "work"), "--cases", "a0p08_quasistatic", "--quiet"]
    assert main(argv) == 0 and "holds results of other parameters" not in capsys.readouterr().err
    row["params"] = {**made, "eps_th": 0.02}  # what it does take is still checked
    (out / "summary.jsonl").write_text(json.dumps(row) + "\n")
    with pytest.raises(SystemExit) as info:
        main(argv)
    assert info.value.code == 2 and "eps_th 0.02 there" in capsys.readouterr().err


def test_validation_summary_of_a_quasistatic_case(tmp_path, capsys):
    """The summary row of a quasi-static case: its events, and the realisations' own solver time
    (which, unlike this process's wall time, also counts parts finished by an earlier process)."""
    import h5py

    from shrinkwarp.analysis.stats import read_stats, resolve_source

    main = runpy.run_path(str(SCRIPTS / "validate.py"))["main"]
    out, work = tmp_path / "out", tmp_path / "work"
    argv = ["quasistatic", "--radius", "5", "--samples", "2", "--device", "cpu", "--adhesions", "0.08",
            "--workers", "1", "--bootstrap", "20", "--quiet", "--keep-raw", "--out", str(out), "--work", str(work)]
    assert main(argv) == 0
    row = json.loads((out / "summary.jsonl").read_text().splitlines()[-1])
    assert row["case"] == "a0p08_quasistatic" and row["steps_are"] == "events" and row["resumed"] is False
    printed = capsys.readouterr().out  # events and solver time, not a cell-steps rate it has none of
    assert f"{row['cpu_time']:.0f} s of solver time" in printed and "cell-steps/s" not in printed
    with h5py.File(work / "a0p08_quasistatic.h5") as f:
        own = [g.attrs["wall_time"] for g in f["realisations"].values()]
        events = [g.attrs["final_step"] for g in f["realisations"].values()]
    assert len(own) == 2 and row["cpu_time"] == sum(own) > 0 and row["steps_mean"] == sum(events) / 2
    assert row["cpu_time"] <= row["solve_time"]  # one worker: the parts ran inside this process's time
    assert 0 < row["d_c"] < 0.4
    # the statistics file names the kept raw file relative to its own folder, not by this machine's path
    stats_path = out / "a0p08_quasistatic_stats.h5"
    attrs = read_stats(stats_path)["attrs"]
    assert attrs["sources_relative_to"] == "statistics folder" and not Path(attrs["source"]).is_absolute()
    assert resolve_source(stats_path, attrs["source"], attrs) == (work / "a0p08_quasistatic.h5").resolve()
    # done: its statistics file records only the quasi-static solver's parameters, and that is
    # not "other parameters" (it was refused as stale, every committed quasi-static case with it)
    assert main(argv) == 0
    assert len((out / "summary.jsonl").read_text().splitlines()) == 1  # not run again


def test_sweep_scaling_script(tmp_path, capsys, monkeypatch):
    """One worker, then two, on the same four jobs: the efficiency is the product of its two
    factors, both runs did the same cell-steps, and a used work folder is refused."""
    import pytest

    pytest.importorskip("distributed")
    campaign = tmp_path / "c.toml"
    campaign.write_text('[campaign]\nname = "s"\nsamples = 4\nsamples_per_job = 1\n\n'
                        '[base]\nrate = 2e-4\nd_max = 0.2\nchunk_steps = 100\nsnapshot_damages = []\n\n'
                        '[grid]\nradius = [5]\n')
    out = tmp_path / "scaling.json"
    argv = [str(campaign), "--jobs", "s_*", "--workers", "2", "--work", str(tmp_path / "w"), "-o", str(out), "--quiet"]
    printed = _run(SCRIPTS / "sweep_scaling.py", argv, capsys, monkeypatch)
    assert "| 2 |" in printed and f"wrote {out}" in printed
    r = json.loads(out.read_text())
    one, many = r["timings"]["one"], r["timings"]["many"]
    assert r["workers"] == 2 and len(r["jobs"]) == 4 and r["devices_many"] == ["cpu"] and r["warmup_time"] > 0
    assert r["campaign_toml"] == campaign.read_text()
    assert one["workers"] == 1 and one["jobs_run"] == many["jobs_run"] == 4 and one["cell_steps"] == many["cell_steps"]
    assert r["efficiency"] == pytest.approx(one["makespan"] / (2 * many["makespan"]))
    for label, t in (("one", one), ("many", many)):  # every job inside the makespan, its time counted
        records = json.loads((tmp_path / "w" / label / "record.json").read_text())["records"]
        assert all(t["started"] <= x["started"] < x["finished"] <= t["finished"] for x in records)
        assert sum(w["busy_time"] for w in t["per_worker"].values()) == pytest.approx(sum(x["wall_time"] for x in records))
        assert 0 < t["mean_busy_fraction"] <= 1

    def refused(args, flag, code=2):
        monkeypatch.setattr(sys, "argv", ["sweep_scaling.py", *args])
        with pytest.raises(SystemExit) as exc:
            runpy.run_path(str(SCRIPTS / "sweep_scaling.py"), run_name="__main__")
        assert exc.value.code == code and flag in capsys.readouterr().err

    refused(argv, "--work")  # its job files are there: they would be skipped, not timed
    # the two runs in two calls: --phase many needs a finished --phase one in the same folder
    split = [str(campaign), "--jobs", "s_*", "--workers", "2", "--work", str(tmp_path / "w2"), "-o", str(out), "--quiet"]
    refused([*split, "--phase", "many"], "--phase")
    assert "now --phase many" in _run(SCRIPTS / "sweep_scaling.py", [*split, "--phase", "one"], capsys, monkeypatch)
    assert f"wrote {out}" in _run(SCRIPTS / "sweep_scaling.py", [*split, "--phase", "many"], capsys, monkeypatch)
    r = json.loads(out.read_text())
    assert r["timings"]["one"]["workers"] == 1 and r["timings"]["many"]["workers"] == 2 and r["warmup_time"] is None
    # --phase many with other jobs than phase one's is refused before it runs anything
    (tmp_path / "w3").mkdir()
    (tmp_path / "w3" / "one").symlink_to(tmp_path / "w2" / "one")
    refused([*split[:2], "s_radius5_s00000", *split[3:6], str(tmp_path / "w3"), *split[7:], "--phase", "many"], "--jobs")
    assert not (tmp_path / "w3" / "many").exists()
    # a failed job: no result, in either phase
    from shrinkwarp import sweep

    def failing(jobs, *, record, **kw):
        records = [{"job": j.name, "status": "failed", "error": "boom"} for j in jobs]
        sweep._write_record(record, jobs, records, 0.0, 1.0, ["0"], "dask")
        return records

    monkeypatch.setattr(sweep, "run_sweep", failing)
    refused([*split[:6], str(tmp_path / "w4"), *split[7:], "--phase", "one"], "jobs failed", code=1)


def test_validation_goes_on_past_a_failed_case_and_reports_what_it_cannot_compare(tmp_path, capsys, monkeypatch):
    """A case that fails (here its analysis) is reported with its kept raw file and the next case
    runs; the exit code says so. A comparison that cannot be made (one realisation) leaves its row
    saying why instead of stopping the report."""
    ns = runpy.run_path(str(SCRIPTS / "validate.py"))
    main, run_case = ns["main"], ns["run_case"]
    out, work = tmp_path / "out", tmp_path / "work"
    argv = ["dt", "--radius", "4", "--samples", "1", "--device", "cpu", "--adhesions", "0.08", "--bootstrap", "5",
            "--quiet", "--out", str(out), "--work", str(work), "--report"]

    def flaky(case, args, out_, work_):
        if case.name.endswith("cdt0p05"):
            (work_ / f"{case.name}.h5").write_bytes(b"")  # the raw file a failed analysis leaves
            raise ValueError("no peak")
        return run_case(case, args, out_, work_)

    main.__globals__["run_case"] = flaky
    try:
        code = main(argv + ["--cases", "*cdt0p[03]*"])
    finally:
        main.__globals__["run_case"] = run_case
    captured = capsys.readouterr()
    assert code == 1 and "1 case(s) failed: a0p08_rate1e-05_cdt0p05" in captured.err
    assert f"a0p08_rate1e-05_cdt0p05: failed: ValueError: no peak (kept in {work}: a0p08_rate1e-05_cdt0p05.h5)" in captured.err
    assert (out / "a0p08_rate1e-05_cdt0p3_stats.h5").is_file()  # the case after the failure ran
    # its reference is not in OUT: the row stands alone; with the reference there, K = 1 cannot be compared
    assert main(argv + ["--cases", "a0p08_rate1e-05"]) == 0
    report = (out / "report.md").read_text()
    assert "| a0p08_rate1e-05_cdt0p3 | a0p08_rate1e-05 | CPU |" in report and "not compared: " in report


def test_validation_checkpoints_by_the_clock_unless_told_chunks(tmp_path, monkeypatch, capsys):
    """A running case checkpoints once a minute by default (--checkpoint-seconds), every N chunks
    with --checkpoint-every N; bad values are refused before any case runs."""
    import pytest

    import shrinkwarp.run

    main = runpy.run_path(str(SCRIPTS / "validate.py"))["main"]
    seen = []

    def spy(*args, **kwargs):  # what the case would run with; then it fails, and is reported
        seen.append((kwargs["checkpoint_every"], kwargs["checkpoint_seconds"]))
        raise RuntimeError("not run here")

    monkeypatch.setattr(shrinkwarp.run, "run_ensemble", spy)
    argv = ["dt", "--radius", "4", "--samples", "1", "--device", "cpu", "--adhesions", "0.08", "--quiet",
            "--work", str(tmp_path / "work"), "--out", str(tmp_path / "out"), "--cases", "a0p08_rate1e-05"]
    assert main(argv) == 1 and main(argv + ["--checkpoint-every", "5"]) == 1
    assert seen == [(0, 60.0), (5, 0.0)] and "not run here" in capsys.readouterr().err
    for bad in (["--checkpoint-seconds", "-1"], ["--checkpoint-every", "-2"]):
        with pytest.raises(SystemExit):
            main(argv + bad)
    assert len(seen) == 2


def test_validation_analyses_a_finished_raw_file_instead_of_rerunning_it(tmp_path, capsys):
    """A case whose raw file finished but whose analysis did not (a kill, a failed analysis) is
    analysed from that file next time, not simulated again."""
    main = runpy.run_path(str(SCRIPTS / "validate.py"))["main"]
    out, work = tmp_path / "out", tmp_path / "work"
    argv = ["dt", "--radius", "4", "--samples", "2", "--device", "cpu", "--adhesions", "0.08", "--bootstrap", "5",
            "--quiet", "--keep-raw", "--out", str(out), "--work", str(work), "--cases", "a0p08_rate1e-05"]
    assert main(argv) == 0
    raw = work / "a0p08_rate1e-05.h5"
    first = json.loads((out / "summary.jsonl").read_text())
    made = raw.stat().st_mtime_ns
    (out / "summary.jsonl").unlink()
    (out / "a0p08_rate1e-05_stats.h5").unlink()
    assert main(argv) == 0
    again = json.loads((out / "summary.jsonl").read_text())
    assert raw.stat().st_mtime_ns == made and again["reused"] and not first["reused"]
    for key in ("steps_mean", "final_damage_mean", "solve_time", "d_c"):
        assert again[key] == first[key], key


def test_validation_summary_with_a_cut_line(tmp_path, capsys):
    """A summary line cut short by a killed writer (or two writers at once) is skipped with a
    warning, not a crash of every later validate.py in the folder; its case counts as not done."""
    read = runpy.run_path(str(SCRIPTS / "validate.py"))["_read_summary"]
    (tmp_path / "summary.jsonl").write_text('{"case": "a", "d_c": 0.2}\n{"case": "b", "d_\n[1, 2]\n')
    assert read(tmp_path) == {"a": {"case": "a", "d_c": 0.2}}
    err = capsys.readouterr().err
    assert "line 2 is not a case's record" in err and "line 3 is not a case's record" in err


def test_rate_study_script(tmp_path, capsys, monkeypatch):
    """Two rates on the same two lattices, the faster run one realisation per file and pooled in
    the other order: peaks paired by lattice seed, run details from the files; a run file gone,
    its rows kept from the summary being replaced, and without that summary taken from the
    statistics file's own record (named missing where the file has none); one file per rate."""
    import h5py
    import numpy as np
    import pytest

    from shrinkwarp import cli

    common = ["--radius", "5", "--d-max", "0.4", "--eps-max", "0.1", "--snapshot-damages", "", "--device", "cpu",
              "--no-plot", "--quiet"]
    analyze = ["--step", "0.005", "--bootstrap", "10", "--no-plot", "--relative-sources"]
    slow_run, slow_stats = tmp_path / "slow.h5", tmp_path / "slow_stats.h5"
    assert cli.main(["run", *common, "--samples", "2", "--rate", "2e-4", "-o", str(slow_run)]) == 0
    assert cli.main(["analyze", str(slow_run), "-o", str(slow_stats), *analyze]) == 0
    fast_runs = [tmp_path / f"fast_r{k}.h5" for k in (1, 0)]
    for k, run in zip((1, 0), fast_runs):
        assert cli.main(["run", *common, "--samples", "1", "--first-sample", str(k), "--rate", "4e-4",
                         "-o", str(run)]) == 0
    fast_stats = tmp_path / "fast_stats.h5"
    assert cli.main(["analyze", *map(str, fast_runs), "-o", str(fast_stats), *analyze]) == 0
    out, png = tmp_path / "summary.json", tmp_path / "peaks.png"
    argv = [str(fast_stats), str(slow_stats), "--out", str(out), "--plot", str(png)]
    _run(SCRIPTS / "rate_study.py", argv, capsys, monkeypatch)
    summary = json.loads(out.read_text())
    slow, fast = summary["rates"]
    assert (slow["rate"], fast["rate"], slow["K"], fast["K"]) == (2e-4, 4e-4, 2, 2)
    assert fast["lattice_seeds"] == slow["lattice_seeds"][::-1]  # realisation 1 first
    (p,) = summary["pairs"]
    assert p["rows"] == 2 and p["compare_stats(reference=fast, other=slow)"]["paired"]
    # the pair's rows follow the faster file: realisation 1, then 0
    diff = [round(slow["peaks_per_realisation"][1 - k] - fast["peaks_per_realisation"][k], 3) for k in range(2)]
    assert p["peak_difference_slow_minus_fast"] == diff
    with h5py.File(slow_run) as f:
        steps = [int(f["realisations"][k].attrs["final_step"]) for k in sorted(f["realisations"])]
    rows = slow["realisations"]
    assert [r["final_step"] for r in rows] == steps and [r["lattice_seed"] for r in rows] == slow["lattice_seeds"]
    assert all(0 < r["strain_at_peak"] <= r["final_strain"] and r["stop_reason"] == "d_max" for r in rows)
    assert "wall_time_s" in fast["realisations"][0] and "file_wall_time_s" in rows[0]  # one realisation a file
    assert [r["file"] for r in fast["realisations"]] == ["fast_r1.h5", "fast_r0.h5"]
    assert "D_s/<D_b> = 0.08, R = 5" in summary["what"] and png.stat().st_size > 10_000
    assert "the defaults but the rate, and eps_max 0.1;" in summary["what"]  # what else is not the default
    fast_runs[0].unlink()  # realisation 1's run file gone: its row is kept from the summary
    slow_run.unlink()
    _run(SCRIPTS / "rate_study.py", argv, capsys, monkeypatch)
    assert json.loads(out.read_text()) == summary
    out.unlink()  # without a summary to keep them from, the statistics files' own records serve
    _run(SCRIPTS / "rate_study.py", argv, capsys, monkeypatch)
    again = json.loads(out.read_text())
    assert "realisations_missing" not in again["rates"][0] and "realisations_missing" not in again["rates"][1]
    assert [r["file"] for r in again["rates"][1]["realisations"]] == [None, "fast_r0.h5"]
    for old_rows, new_rows in ((rows, again["rates"][0]["realisations"]),
                               (fast["realisations"][:1], again["rates"][1]["realisations"][:1])):
        for a, b in zip(old_rows, new_rows):  # the same as from the run files, but the wall time
            assert b["from"] == "statistics file"
            assert {k: b[k] for k in ("lattice_seed", "final_step", "final_damage", "final_strain", "stop_reason",
                                      "strain_at_peak")} == {k: a[k] for k in b if k not in ("file", "from")}
    with h5py.File(fast_stats, "r+") as f:  # a statistics file of before these records: the rows are named
        for name in ("final_step", "final_damage", "final_strain", "stop_reason", "strain"):
            del f["per_realisation"][name]
    out.unlink()
    _run(SCRIPTS / "rate_study.py", argv, capsys, monkeypatch)
    again = json.loads(out.read_text())
    assert again["rates"][1]["realisations_missing"] == [fast["lattice_seeds"][0]]
    assert [r["file"] for r in again["rates"][1]["realisations"]] == ["fast_r0.h5"]
    copy = tmp_path / "other" / "slow2_stats.h5"  # two files of one rate are refused
    copy.parent.mkdir()
    copy.write_bytes(slow_stats.read_bytes())
    monkeypatch.setattr(sys, "argv", ["rate_study.py", str(slow_stats), str(copy), "--out", str(out)])
    with pytest.raises(SystemExit, match="both at rate 0.0002"):
        runpy.run_path(str(SCRIPTS / "rate_study.py"), run_name="__main__")
    # a third rate on three lattices: the only file of its K, so no full-K pair; compared when asked for
    third_run, third_stats = tmp_path / "third.h5", tmp_path / "third_stats.h5"
    assert cli.main(["run", *common, "--samples", "3", "--rate", "8e-4", "-o", str(third_run)]) == 0
    assert cli.main(["analyze", str(third_run), "-o", str(third_stats), *analyze]) == 0
    three = [str(slow_stats), str(fast_stats), str(third_stats)]
    _run(SCRIPTS / "rate_study.py", [*three, "--out", str(out)], capsys, monkeypatch)
    assert [(p["slow"], p["fast"]) for p in json.loads(out.read_text())["pairs"]] == [(2e-4, 4e-4), (4e-4, 8e-4)]
    _run(SCRIPTS / "rate_study.py", [*three, "--out", str(out), "--pair", "2e-4:8e-4", "--pair", "2e-4:4e-4"],
         capsys, monkeypatch)
    summary = json.loads(out.read_text())
    pairs, third = summary["pairs"], summary["rates"][2]
    assert [(p["slow"], p["fast"]) for p in pairs] == [(2e-4, 4e-4), (4e-4, 8e-4), (2e-4, 8e-4)]
    assert third["K"] == 3 and pairs[2]["rows"] == 2  # realisations 0 and 1, in the faster file's order
    assert pairs[2]["peak_difference_slow_minus_fast"] == [
        round(slow["peaks_per_realisation"][k] - third["peaks_per_realisation"][k], 3) for k in range(2)]
    # --limit: a line through the mean peaks of the lowest rates, over the lattices they share
    _run(SCRIPTS / "rate_study.py", [*three, "--out", str(out), "--limit", "3"], capsys, monkeypatch)
    summary = json.loads(out.read_text())
    line, rates = summary["linear_limit"], summary["rates"]
    assert line["rates"] == [2e-4, 4e-4, 8e-4] and line["lattices"] == 2
    by_seed = [dict(zip(e["lattice_seeds"], e["peaks_per_realisation"])) for e in rates]
    means = [np.mean([m[seed] for seed in rates[0]["lattice_seeds"]]) for m in by_seed]
    slope, intercept = np.polyfit(line["rates"], means, 1)
    assert line["mean_peaks"] == pytest.approx(means, abs=1e-4)  # (the summary's peaks are rounded)
    assert line["intercept"] == pytest.approx(intercept, abs=1e-4) and line["slope"] == pytest.approx(slope, rel=1e-3)
    assert line["intercept_err"] >= 0 and line["resamples"] == 4000
    for bad in ("1", "4"):
        monkeypatch.setattr(sys, "argv", ["rate_study.py", *three, "--out", str(out), "--limit", bad])
        with pytest.raises(SystemExit, match="give 2 to 3"):
            runpy.run_path(str(SCRIPTS / "rate_study.py"), run_name="__main__")
    for bad, why in (("8e-4:2e-4", "lower value comes first"), ("1e-3:2e-4", "no statistics file at rate 0.001"),
                     ("2e-4", "as SLOW:FAST"), ("slow:8e-4", "'slow' is not a number")):
        monkeypatch.setattr(sys, "argv", ["rate_study.py", *three, "--out", str(out), "--pair", bad])
        with pytest.raises(SystemExit, match=why):
            runpy.run_path(str(SCRIPTS / "rate_study.py"), run_name="__main__")


def test_rate_radius_script(tmp_path, capsys, monkeypatch):
    """Files of two radii: pairs at the same s R and at the same s, each the larger radius minus
    the smaller with the errors combined; one radius alone, or two files of one radius and rate,
    are refused."""
    import math

    import pytest

    from shrinkwarp import cli

    common = ["--d-max", "0.4", "--eps-max", "0.1", "--snapshot-damages", "", "--device", "cpu", "--samples", "2",
              "--no-plot", "--quiet"]
    files = {}
    for radius, rate in ((4, 5e-4), (5, 4e-4), (5, 5e-4)):
        run, stats = tmp_path / f"r{radius}_{rate:g}.h5", tmp_path / f"r{radius}_{rate:g}_stats.h5"
        assert cli.main(["run", "--radius", str(radius), "--rate", str(rate), *common, "-o", str(run)]) == 0
        assert cli.main(["analyze", str(run), "-o", str(stats), "--step", "0.005", "--bootstrap", "10",
                         "--no-plot"]) == 0
        files[radius, rate] = stats
    out, png = tmp_path / "rr.json", tmp_path / "rr.png"
    _run(SCRIPTS / "rate_radius.py", [*map(str, files.values()), "--out", str(out), "--plot", str(png)],
         capsys, monkeypatch)
    summary = json.loads(out.read_text())
    entries = {(e["radius"], e["rate"]): e for e in summary["entries"]}
    assert set(entries) == {(4.0, 5e-4), (5.0, 4e-4), (5.0, 5e-4)} and summary["differing_parameters"] == {}
    assert all(e["K"] == 2 and e["rate_times_radius"] == pytest.approx(e["radius"] * e["rate"])
               for e in entries.values())
    (same_sr,), (same_s,) = summary["same_rate_times_radius"], summary["same_rate"]
    for pair, other in ((same_sr, entries[5.0, 4e-4]), (same_s, entries[5.0, 5e-4])):
        small = entries[4.0, 5e-4]
        assert pair["radii"] == [4.0, 5.0] and pair["rates"] == [5e-4, other["rate"]]
        for key, err in (("peaks_mean", "peaks_sem"), ("d_c", "d_c_err")):
            assert pair[key]["difference"] == pytest.approx(other[key] - small[key], abs=2e-4)
            assert pair[key]["error"] == pytest.approx(math.hypot(other[err], small[err]), abs=2e-4)
    assert summary["same_rate_times_radius_squared"] == []  # 8e-3, 1e-2, 1.25e-2: no pair
    tally = summary["tally"]
    assert tally["same_rate_times_radius"]["pairs"] == tally["same_rate"]["pairs"] == 1
    assert tally["same_rate_times_radius"]["mean_z"] == round(same_sr["peaks_mean"]["z"], 2)
    assert tally["same_rate_times_radius_squared"] == {"pairs": 0, "mean_z": None, "sum_z2": 0.0, "within_2": 0}
    assert png.stat().st_size > 10_000
    for argv, why in (([files[5, 4e-4], files[5, 5e-4]], "all of one radius"),
                      ([files[4, 5e-4], files[5, 4e-4], files[5, 4e-4]], "one statistics file per radius and rate")):
        monkeypatch.setattr(sys, "argv", ["rate_radius.py", *map(str, argv), "--out", str(out)])
        with pytest.raises(SystemExit, match=why):
            runpy.run_path(str(SCRIPTS / "rate_radius.py"), run_name="__main__")


def test_rate_study_of_another_parameter(tmp_path, capsys, monkeypatch):
    """--param damping: files that differ in the damping, paired by lattice seed, the list and the
    pair's ends named for a parameter that is not the rate; another parameter that differs is named."""
    import pytest

    from shrinkwarp import cli

    common = ["--radius", "5", "--samples", "2", "--d-max", "0.4", "--eps-max", "0.1", "--snapshot-damages", "",
              "--device", "cpu", "--no-plot", "--quiet"]
    stats = {}
    for gamma, rate in ((0.1, "2e-4"), (0.2, "2e-4"), (0.4, "4e-4")):
        run, stats[gamma] = tmp_path / f"g{gamma}.h5", tmp_path / f"g{gamma}_stats.h5"
        assert cli.main(["run", *common, "--damping", str(gamma), "--rate", rate, "-o", str(run)]) == 0
        assert cli.main(["analyze", str(run), "-o", str(stats[gamma]), "--step", "0.005", "--bootstrap", "10",
                         "--no-plot"]) == 0
    out, png = tmp_path / "damping.json", tmp_path / "damping.png"

    def study(*argv):  # the script's stderr
        monkeypatch.setattr(sys, "argv", ["rate_study.py", *map(str, argv), "--param", "damping", "--out", str(out)])
        runpy.run_path(str(SCRIPTS / "rate_study.py"), run_name="__main__")
        return capsys.readouterr().err

    capsys.readouterr()
    assert "differs" not in study(stats[0.2], stats[0.1], "--rest", stats[0.1], "--plot", png)  # the damping only
    summary = json.loads(out.read_text())
    assert "rates" not in summary and [e["damping"] for e in summary["values"]] == [0.1, 0.2]
    (p,) = summary["pairs"]
    assert (p["low"], p["high"], p["rows"]) == (0.1, 0.2, 2)
    assert "the defaults but the damping, and eps_max 0.1, rate 0.0002;" in summary["what"]
    low, high = summary["values"]
    assert p["peak_difference_low_minus_high"] == [
        round(a - b, 3) for a, b in zip(low["peaks_per_realisation"], high["peaks_per_realisation"])]
    assert p["compare_stats(reference=high, other=low)"]["paired"] and png.stat().st_size > 10_000
    assert "warning: rate differs between the files: 0.0002, 0.0004" in study(stats[0.1], stats[0.4])
    assert "the defaults but the damping, and eps_max 0.1 (rate 0.0002, 0.0004 in different files);" \
        in json.loads(out.read_text())["what"]
    # --param adhesion: the description names no single D_s/<D_b>, only what the files share
    run, stats_a = tmp_path / "a0.3.h5", tmp_path / "a0.3_stats.h5"
    assert cli.main(["run", *common, "--adhesion", "0.3", "--rate", "2e-4", "-o", str(run)]) == 0
    assert cli.main(["analyze", str(run), "-o", str(stats_a), "--step", "0.005", "--bootstrap", "10", "--no-plot"]) == 0
    monkeypatch.setattr(sys, "argv", ["rate_study.py", str(stats_a), str(stats[0.1]), "--param", "adhesion",
                                      "--out", str(out), "--plot", str(png)])
    runpy.run_path(str(SCRIPTS / "rate_study.py"), run_name="__main__")
    summary = json.loads(out.read_text())
    assert [e["adhesion"] for e in summary["values"]] == [0.08, 0.3] and summary["pairs"][0]["rows"] == 2
    assert summary["what"].startswith("R = 5, seed") and "D_s/<D_b> =" not in summary["what"]
    study(stats_a, stats[0.2])  # a named parameter that differs is not given the first file's value
    what = json.loads(out.read_text())["what"]
    assert what.startswith("R = 5, seed") and "(adhesion 0.08, 0.3 in different files)" in what
    monkeypatch.setattr(sys, "argv", ["rate_study.py", str(stats[0.1]), "--param", "contact_outlines", "--out", str(out)])
    with pytest.raises(SystemExit, match="no number for contact_outlines"):  # a study needs numbers
        runpy.run_path(str(SCRIPTS / "rate_study.py"), run_name="__main__")


def test_strip_source_paths(tmp_path, capsys, monkeypatch):
    """A statistics file pooled from two run files records them as absolute paths; the script
    cuts them to the files' names, leaves no trace of them in the file's bytes and changes
    nothing else; a file without absolute paths is left byte for byte; --check tells them apart."""
    import h5py
    import numpy as np

    from shrinkwarp import cli
    from shrinkwarp.analysis.stats import read_stats

    runs = []
    for first in (0, 4):
        runs.append(tmp_path / f"run{first}.h5")
        assert cli.main(["percolate", "--radius", "6", "--samples", "4", "--first-sample", str(first), "--quiet",
                         "-o", str(runs[-1])]) == 0
    stats = tmp_path / "pooled_stats.h5"
    assert cli.main(["analyze", *map(str, runs), "-o", str(stats), "--step", "0.01", "--bootstrap", "20",
                     "--no-plot", "--absolute-sources"]) == 0
    with h5py.File(stats, "r+") as f:
        # as a diverged realisation of run 4 would be recorded (none diverges in percolation)
        f.attrs["excluded_json"] = json.dumps([f"{runs[1]}:00002"])
    with h5py.File(stats) as f:
        before_attrs = {k: f.attrs[k] for k in f.attrs}
        before_types = {k: f.attrs.get_id(k).dtype for k in f.attrs}
    assert json.loads(before_attrs["sources_json"]) == [str(r) for r in runs]  # tmp_path is absolute
    before = read_stats(stats)
    script = SCRIPTS / "strip_source_paths.py"

    def run(*argv):
        monkeypatch.setattr(sys, "argv", [str(script), *map(str, argv)])
        try:
            runpy.run_path(str(script), run_name="__main__")
        except SystemExit as exc:
            return exc.code or 0
        return 0

    assert run("--check", stats) == 1 and "1 of 1 file(s) record absolute paths" in capsys.readouterr().out
    assert run(stats) == 0 and "2 absolute path(s) cut" in capsys.readouterr().out
    data = stats.read_bytes()
    assert str(tmp_path).encode() not in data
    after = read_stats(stats)
    assert json.loads(after["attrs"]["sources_json"]) == ["run0.h5", "run4.h5"] and after["attrs"]["source"] == "run0.h5"
    assert json.loads(after["attrs"]["excluded_json"]) == ["run4.h5:00002"]
    with h5py.File(stats) as f:
        assert {k: f.attrs.get_id(k).dtype for k in f.attrs if k not in ("source", "sources_json", "excluded_json")} \
            == {k: t for k, t in before_types.items() if k not in ("source", "sources_json", "excluded_json")}
    for key, value in before_attrs.items():
        if key not in ("source", "sources_json", "excluded_json"):
            numeric = np.asarray(value).dtype.kind in "fc"
            assert np.array_equal(after["attrs"][key], value, equal_nan=numeric), key
    for group in ("curves", "per_realisation"):
        assert before[group].keys() == after[group].keys()
        for key in before[group]:  # stop_reason is text
            numeric = np.asarray(before[group][key]).dtype.kind in "fc"
            assert np.array_equal(before[group][key], after[group][key], equal_nan=numeric), (group, key)
        assert group == "curves" or "stop_reason" in before[group]
    assert np.array_equal(before["critical"]["boot_d_c"], after["critical"]["boot_d_c"])
    assert len(before["distributions"]) == len(after["distributions"])
    # nothing left to cut: untouched, and --check passes; --compact copies it all the same
    assert run(stats) == 0 and stats.read_bytes() == data
    assert run("--check", stats) == 0
    assert run("--compact", stats) == 0 and "compacted" in capsys.readouterr().out
    compacted = read_stats(stats)
    assert np.array_equal(compacted["per_realisation"]["m_av"], before["per_realisation"]["m_av"], equal_nan=True)
    assert compacted["attrs"]["sources_json"] == after["attrs"]["sources_json"]


def _tail_job(path, first, dts, cells, a, b, params=None, solve=None):
    """A run file as job_tail_cost.py reads it: realisation k takes 1 / dt[k] steps and has
    cells[k] cells; its solve time a x (most steps) + b x (cell-steps) unless ``solve`` is given."""
    import h5py
    import numpy as np

    steps = np.round(1.0 / np.asarray(dts)).astype(int)
    cells = np.asarray(cells)
    with h5py.File(path, "w") as f:
        f.attrs.update(format="shrinkwarp.run", complete=True)
        f.attrs["params_json"] = json.dumps({"radius": 30, "adhesion": 0.08, "c_dt": 0.2, "first_sample": first,
                                             "samples": len(dts), **(params or {})})
        f.attrs["device_name"] = "test card"
        f.attrs["solve_time"] = solve if solve is not None else a * steps.max() + b * (steps * cells).sum()
        for k, (n, dt, c) in enumerate(zip(steps, dts, cells)):
            g = f.create_group(f"realisations/{first + k:05d}")
            g.attrs.update(final_step=n + 7, start_step=7, dt=dt, num_cells=int(c))


def test_job_tail_cost_sorts_by_dt_and_fits_the_tail(tmp_path, capsys, monkeypatch):
    import re

    a, b = 50e-6, 300e-12
    # four jobs of two, each with one of the four slowest lattices (dt in 1e-6: 1, 1.25, 2, 1.5)
    dts = [[1e-6, 4e-6], [1.25e-6, 5e-6], [2e-6, 2.5e-6], [1.5e-6, 3e-6]]
    files = []
    for j, d in enumerate(dts):
        files.append(tmp_path / f"p_s{2 * j:05d}.h5")
        _tail_job(files[-1], 2 * j, d, [50_000, 150_000], a, b)
    # another grid point: a job of three and one of one, where the direction of the sort matters
    for first, d in ((0, [1e-6, 4e-6, 5e-6]), (3, [2e-6])):
        files.append(tmp_path / f"q_s{first:05d}.h5")
        _tail_job(files[-1], first, d, [500] * len(d), a, b, params={"adhesion": 5.0})
    out = _run(SCRIPTS / "job_tail_cost.py", [str(f) for f in files], capsys, monkeypatch)
    p_lines = out.split("adhesion 5.0")[0]
    q_lines = out.split("adhesion 5.0")[1]
    # unsorted: 1 + 0.8 + 0.5 + 0.667 million steps; by dt the jobs are {1, 1.25}, {1.5, 2},
    # {2.5, 3}, {4, 5} (in 1e-6): 1 + 0.667 + 0.4 + 0.25
    assert "R = 30, adhesion 0.08" in p_lines and "summed most steps 2.97 million, by dt 2.32 million" in p_lines
    fit = re.search(r"fit over 4 jobs: a = (\d+) us per step, b = (\d+) ps", p_lines)
    assert fit and (int(fit[1]), int(fit[2])) == (50, 300)
    # saved: a x (2.967 - 2.317) million steps = 32.5 s
    assert re.search(r"would save 3[23] s", p_lines)
    # q: 1 + 0.5 million unsorted; smallest dt first, {1, 2, 4} and {5}: 1 + 0.2 (the other way
    # round, {5, 4, 2} and {1}, would give 0.5 + 1); two jobs, so no fit
    assert "summed most steps 1.50 million, by dt 1.20 million" in q_lines and "no fit" in q_lines

    # a job far faster than its point's others reads as resumed and stays out of the fit
    _tail_job(files[3], 6, dts[3], [50_000, 150_000], a, b, solve=1.0)
    out = _run(SCRIPTS / "job_tail_cost.py", [str(f) for f in files[:4]], capsys, monkeypatch)
    assert "resumed? left out of the fit" in out
    fit = re.search(r"fit over 3 jobs: a = (\d+) us per step, b = (\d+) ps", out)
    assert fit and (int(fit[1]), int(fit[2])) == (50, 300)


def test_job_tail_cost_refuses_a_file_without_realisations(tmp_path, capsys, monkeypatch):
    import h5py
    import pytest

    bad = tmp_path / "bad.h5"
    with h5py.File(bad, "w") as f:
        f.attrs.update(format="shrinkwarp.run", complete=True, params_json="{}")
        f.create_group("realisations")
    monkeypatch.setattr(sys, "argv", ["job_tail_cost.py", str(bad)])
    with pytest.raises(SystemExit) as exc:
        runpy.run_path(str(SCRIPTS / "job_tail_cost.py"), run_name="__main__")
    assert exc.value.code == 2 and "no realisations" in capsys.readouterr().err
