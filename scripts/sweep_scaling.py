"""Scaling of a sweep over several workers (issue 9): the same jobs on one worker, then on N.

    python scripts/sweep_scaling.py scripts/paper_campaign.toml --jobs 'paper_adhesion5_radius60_*' \
        --gpus 4 --work scaling_work -o scaling.json          # one worker per GPU, cuda:0 .. cuda:3
    python scripts/sweep_scaling.py campaign.toml --workers 2 --work w -o s.json   # CPU jobs

The slice runs twice in this process's lease, into WORK/one (one worker: cuda:0, or one CPU
worker) and WORK/many (N workers), each on a fresh dask LocalCluster, with ``run_sweep``'s
record. The scaling efficiency is E = T_1 / (N T_N), T the makespans (cluster start-up
included), and it factors exactly into two parts (W the sum of the jobs' wall times, b the
workers' mean busy fraction, T = W / (n b)):

    E = (b_N / b_1) * (W_1 / W_N)

b_N / b_1: time the N workers spent not running jobs (start-up, scheduling, the idle tail when
the jobs do not divide evenly); W_1 / W_N: jobs running slower beside each other (shared host
cores, memory, PCIe, file system). The jobs are deterministic, so both runs do the same
cell-steps; the script checks that. A tiny run first fills Warp's kernel cache, so that neither
run pays the compile (each worker's loading of the cached modules stays in). A failed job's
attempts count as idle time; the script computes nothing when a job failed. Give the slice at
least N jobs of similar size, and enough work for several minutes per worker, or start-up
dominates. Where one call may not run that long, ``--phase one`` and then ``--phase many`` (same
WORK, same machine) make the two runs separately; the second writes the result.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from shrinkwarp.params import ParameterError
from shrinkwarp.sweep import expand_jobs, load_campaign, run_sweep, select_jobs


def _jobs(campaign_path: Path, out: Path, patterns: str):
    campaign = load_campaign(campaign_path)
    campaign["campaign"]["output_dir"] = str(out.resolve())
    return select_jobs(expand_jobs(campaign, root=campaign_path.resolve().parent), patterns, str(campaign_path))


def warm_up(job, work: Path) -> float:
    """A tiny run of the slice's kind on its first device, so that Warp's kernel cache on disk is
    filled before anything is timed (a cold cache would make the one-worker run pay the compile
    and overstate E); returns its wall time. Each worker process still loads the modules from
    the cache when its first job starts, which is part of the sweep's cost and stays in."""
    import time

    from shrinkwarp.run import run_ensemble

    p = job.params
    device = "cuda:0" if p.device.startswith("cuda") else p.device
    params = p.replace(radius=4.0, samples=1, first_sample=0, d_max=0.05, rate=max(p.rate, 1e-3),
                       snapshot_damages=(), device=device)
    path = work / "warmup.h5"
    start = time.perf_counter()
    run_ensemble(params, path, progress=False)
    path.unlink()
    return time.perf_counter() - start


def scaling(one: dict, many: dict) -> dict:
    """E and its two factors from the timings of the one-worker and the N-worker run."""
    if one["workers"] != 1:
        raise ValueError(f"the one-worker run had {one['workers']} workers")
    n = many["workers"]
    walls = [sum(w["busy_time"] for w in t["per_worker"].values()) for t in (one, many)]
    speedup = one["makespan"] / many["makespan"]
    return {
        "workers": n,
        "makespan_one": one["makespan"], "makespan_many": many["makespan"], "speedup": speedup,
        "efficiency": speedup / n,
        "busy_fraction_one": one["mean_busy_fraction"], "busy_fraction_many": many["mean_busy_fraction"],
        "busy_factor": many["mean_busy_fraction"] / one["mean_busy_fraction"],
        "job_wall_one": walls[0], "job_wall_many": walls[1], "job_slowdown": walls[1] / walls[0],
        "cell_steps_per_second_one": one["cell_steps_per_second"],
        "cell_steps_per_second_per_worker_many": many["cell_steps_per_second_per_worker"],
        "startup_many": min(w["idle_before_first"] for w in many["per_worker"].values()),
        "mean_idle_before_first_many": sum(w["idle_before_first"] for w in many["per_worker"].values()) / n,
        "mean_idle_after_last_many": sum(w["idle_after_last"] for w in many["per_worker"].values()) / n,
    }


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("campaign", type=Path)
    parser.add_argument("--jobs", required=True, help="comma-separated shell patterns of job names (the slice)")
    group = parser.add_mutually_exclusive_group(required=True)
    group.add_argument("--gpus", type=int, help="CUDA jobs: N workers, one per GPU")
    group.add_argument("--workers", type=int, help="CPU jobs: N CPU workers")
    parser.add_argument("--work", type=Path, required=True, help="folder for the two runs' job files (new or empty)")
    parser.add_argument("-o", "--output", type=Path, default=Path("sweep_scaling.json"))
    parser.add_argument("--phase", choices=("both", "one", "many"), default="both",
                        help="run both, or only the one-worker run, or only the N-worker run (then the result)")
    parser.add_argument("--quiet", action="store_true")
    args = parser.parse_args(argv)
    n = args.gpus if args.gpus is not None else args.workers
    try:
        if n is None or n < 2:
            raise ParameterError("--gpus/--workers", "an integer >= 2 (the one-worker run is made anyway)", n)
        todo = {"both": ("one", "many"), "one": ("one",), "many": ("many",)}[args.phase]
        for label in todo:
            if (args.work / label).exists() and any((args.work / label).iterdir()):
                raise ParameterError("--work", "a folder without this run's job files (finished jobs would be "
                                     "skipped, not timed)", str(args.work / label))
        if args.phase == "many" and not (args.work / "one" / "record.json").is_file():
            raise ParameterError("--phase", "many after a finished --phase one in the same --work",
                                 str(args.work / "one" / "record.json"))
        slices = {label: _jobs(args.campaign, args.work / label, args.jobs) for label in todo}
        runs = {}
        if args.phase == "many":  # the N-worker run must time what the one-worker run timed
            runs["one"] = json.loads((args.work / "one" / "record.json").read_text())
            names = [j.name for j in slices["many"]]
            if runs["one"]["jobs"] != names:
                raise ParameterError("--jobs", "the jobs of --phase one", f"{len(names)} jobs, "
                                     f"not the {len(runs['one']['jobs'])} of {args.work / 'one' / 'record.json'}")
            devices = {r.get("device", "") for r in runs["one"]["records"]}
            if any(d.startswith("cuda") != (args.gpus is not None) for d in devices):
                raise ParameterError("--gpus/--workers", "the kind of --phase one", ", ".join(sorted(devices)))
        warmup = None
        if "one" in todo:
            args.work.mkdir(parents=True, exist_ok=True)
            warmup = warm_up(slices["one"][0], args.work)
        for label, count in (("one", 1), ("many", n)):
            if label not in todo:
                continue
            jobs = slices[label]
            if not args.quiet:
                print(f"{label}: {len(jobs)} jobs on {count} worker(s)", file=sys.stderr)
            record = args.work / label / "record.json"
            sizes = {"device_count": count} if args.gpus is not None else {"workers": count}
            run_sweep(jobs, progress=not args.quiet, record=record, **sizes)
            runs[label] = json.loads(record.read_text())
    except ParameterError as exc:
        print(f"sweep_scaling: error: {exc}", file=sys.stderr)
        return 2
    failed = [r["job"] for run in runs.values() for r in run["records"] if r["status"] == "failed"]
    if failed:
        print(f"sweep_scaling: jobs failed, no scaling computed: {', '.join(failed)}", file=sys.stderr)
        return 1
    if args.phase == "one":
        print(f"wrote {args.work / 'one' / 'record.json'} (the one-worker run; now --phase many)")
        return 0
    one, many = runs["one"]["timing"], runs["many"]["timing"]
    if one["cell_steps"] != many["cell_steps"]:
        print(f"sweep_scaling: the two runs did different cell-steps ({one['cell_steps']} and "
              f"{many['cell_steps']}): not the same jobs, or a job resumed; nothing written", file=sys.stderr)
        return 1
    result = scaling(one, many)
    result["jobs"] = runs["many"]["jobs"]
    result["devices_many"] = sorted({d for w in many["per_worker"].values() for d in w["devices"]})
    result["campaign"] = str(args.campaign)
    result["campaign_toml"] = args.campaign.read_text()  # the parameters of the jobs timed
    result["version"] = runs["many"]["version"]
    result["warmup_time"] = warmup  # this call's warm-up (None in --phase many)
    result["timings"] = {"one": one, "many": many}
    args.output.parent.mkdir(parents=True, exist_ok=True)
    args.output.write_text(json.dumps(result, indent=1) + "\n")
    print(f"| workers | makespan 1 / N (s) | speed-up | efficiency | busy fraction 1 / N | job slowdown | "
          f"idle before first / after last (s, mean) |\n| --- | --- | --- | --- | --- | --- | --- |\n"
          f"| {n} | {result['makespan_one']:.1f} / {result['makespan_many']:.1f} | {result['speedup']:.2f} | "
          f"{result['efficiency']:.1%} | {result['busy_fraction_one']:.3f} / {result['busy_fraction_many']:.3f} | "
          f"{result['job_slowdown']:.3f} | {result['mean_idle_before_first_many']:.1f} / "
          f"{result['mean_idle_after_last_many']:.1f} |")
    print(f"wrote {args.output}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
