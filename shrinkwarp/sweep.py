"""``shrinkwarp sweep``: a parameter study as independent jobs on a dask.distributed cluster.

A campaign file (TOML) names a base parameter set, a grid of parameter lists whose cartesian
product is swept, and the number of realisations per grid point, split into jobs of
``samples_per_job`` realisations (``first_sample`` offsets, so a job's realisations are those of
one big run)::

    [campaign]
    name = "adhesion"
    output_dir = "sweep_out"
    samples = 100            # realisations per grid point
    samples_per_job = 25
    checkpoint_every = 10    # chunks between checkpoints of a running job, or instead
    # checkpoint_seconds = 60  # seconds (at the next chunk's end): the same cost on any card

    [base]                   # any Params field
    rate = 1e-5
    device = "cuda"          # "cuda": each worker its own GPU (worker k -> cuda:k; cuda:0 where a
                             # worker sees one GPU, e.g. pinned by CUDA_VISIBLE_DEVICES)

    [grid]                   # lists; every combination is a grid point
    radius = [30, 60]
    adhesion = [0.08, 1.0]

    [[override]]             # optional, any number, applied in order: grid points that match
    where = {adhesion = [1.0, 5.0]}   # (a value or a list of values per grid key)
    set = {d_max = 0.8}               # get these Params fields
    strain_estimate = 0.014           # and this shrinkage for the --dry-run estimate
    samples_per_job = 100             # and jobs of this many realisations

Each job writes its own run file. A job whose file is complete is skipped, so rerunning a
finished sweep does no work; a job with a checkpoint resumes from it; a job on a worker that dies
is rerun elsewhere (and resumes from its checkpoint). By default the jobs run on a LocalCluster on
this machine (one worker per GPU, or CPU workers); ``--scheduler ADDRESS`` uses an existing
scheduler instead, which is how a SLURM or Kubernetes cluster is reached (dask-jobqueue,
dask-kubernetes: start the cluster there and pass its scheduler address).
"""

from __future__ import annotations

import collections
import itertools
import json
import math
import time
from dataclasses import dataclass
from pathlib import Path

from .params import DYNAMIC_SOLVER_VERSION, PARAM_NAMES, Params, ParameterError, describe_differences, read_toml

__all__ = ["Job", "cuda_device_for", "done_elsewhere", "expand_jobs", "load_campaign", "run_job", "run_serial",
           "run_sweep", "select_jobs", "sweep_timing"]


@dataclass(frozen=True)
class Job:
    """One batch of realisations of one grid point, written to ``path``."""

    name: str
    params: Params
    path: Path
    checkpoint_every: int
    strain_estimate: float | None = None  # shrinkage to d_max for --dry-run, from an [[override]]
    checkpoint_seconds: float = 0.0  # instead of checkpoint_every (run_ensemble)


def load_campaign(path) -> dict:
    """Read and check a campaign file; raises ParameterError naming the problem."""
    data = read_toml(path, "campaign")
    unknown = set(data) - {"campaign", "base", "grid", "override"}
    if unknown:
        raise ParameterError("campaign", "tables [campaign], [base], [grid] and [[override]]", ", ".join(sorted(unknown)))
    # TOML keys may be written d-max or d_max: normalise every parameter name once, before any check
    for table in ("base", "grid"):
        if table in data:
            data[table] = _normalised(data[table], table)
    if isinstance(data.get("override"), list):
        for o in data["override"]:
            if isinstance(o, dict):
                for part in ("where", "set"):
                    if isinstance(o.get(part), dict):
                        o[part] = _normalised(o[part], "override")
    campaign = data.get("campaign", {})
    for key in campaign:
        if key not in ("name", "output_dir", "samples", "samples_per_job", "checkpoint_every", "checkpoint_seconds"):
            raise ParameterError("campaign", "keys name, output_dir, samples, samples_per_job, checkpoint_every, "
                                 "checkpoint_seconds", key)
    for table in ("base", "grid"):
        for key in data.get(table, {}):
            if key not in PARAM_NAMES or key in ("samples", "first_sample"):
                raise ParameterError(table, "Params fields other than samples and first_sample", key)
    for key, values in data.get("grid", {}).items():
        if not isinstance(values, list) or not values:
            raise ParameterError(f"grid.{key}", "a non-empty list", values)
    overrides = data.get("override", [])
    if not isinstance(overrides, list):
        raise ParameterError("override", "an array of tables, [[override]]", overrides)
    grid = data.get("grid", {})
    for n, o in enumerate(overrides):
        name = f"override[{n}]"
        if (not isinstance(o, dict) or set(o) - {"where", "set", "strain_estimate", "samples_per_job"}
                or "where" not in o or not ({"set", "strain_estimate", "samples_per_job"} & set(o))):
            raise ParameterError(name, "a table with where = {...} and set = {...}, strain_estimate and/or "
                                 "samples_per_job", o)
        where, values = o["where"], o.get("set", {})
        if not isinstance(where, dict) or not where or set(where) - set(grid):
            raise ParameterError(f"{name}.where", "a table of grid keys", where)
        for key, wanted in where.items():
            for v in wanted if isinstance(wanted, list) else [wanted]:
                if isinstance(v, (list, dict)) or v not in grid[key]:  # a typo would otherwise match nothing
                    raise ParameterError(f"{name}.where.{key}", f"values of grid.{key} {grid[key]}", v)
        if not isinstance(values, dict):
            raise ParameterError(f"{name}.set", "a table of Params fields", values)
        for key in values:
            if key not in PARAM_NAMES or key in ("samples", "first_sample") or key in grid:
                raise ParameterError(f"{name}.set", "Params fields other than samples, first_sample and the grid keys", key)
        try:  # a bad value is named here, with its override, not later by the job it reaches
            Params(**{**data.get("base", {}), **{k: v[0] for k, v in grid.items()}, **values})
        except ParameterError as exc:
            raise ParameterError(f"{name}.set.{exc.name}", exc.accepted, values.get(exc.name)) from None
        if "strain_estimate" in o:
            v = o["strain_estimate"]
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not 0 < v < 1:
                raise ParameterError(f"{name}.strain_estimate", "a number in (0, 1)", v)
        if "samples_per_job" in o:
            v = o["samples_per_job"]
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ParameterError(f"{name}.samples_per_job", "a positive integer", v)
    return data


def _normalised(table, name):
    if not isinstance(table, dict):
        raise ParameterError(name, "a table", table)
    out = {}
    for key, value in table.items():
        norm = key.replace("-", "_")
        if norm in out:
            raise ParameterError(name, "each parameter once", key)
        out[norm] = value
    return out


def _matches(where: dict, point: dict) -> bool:
    return all(point[k] in (v if isinstance(v, list) else [v]) for k, v in where.items())


def expand_jobs(campaign: dict, *, root: Path | None = None) -> list[Job]:
    """The jobs of a campaign: grid points x realisation batches, in a fixed order."""
    meta = campaign.get("campaign", {})
    name = str(meta.get("name", "sweep"))
    out = Path(meta.get("output_dir", "sweep_out"))
    if root is not None and not out.is_absolute():
        out = root / out
    samples = meta.get("samples", 4)
    per_job = meta.get("samples_per_job", samples)
    seconds = meta.get("checkpoint_seconds", 0.0)
    if isinstance(seconds, bool) or not isinstance(seconds, (int, float)) or not (0 <= seconds < math.inf):
        raise ParameterError("campaign.checkpoint_seconds", "a number >= 0", seconds)
    if seconds and meta.get("checkpoint_every", 0) != 0:
        raise ParameterError("campaign.checkpoint_seconds", "no checkpoint_every beside it (one or the other)", seconds)
    every = meta.get("checkpoint_every", 0 if seconds else 10)
    for key, value, ok in (("samples", samples, samples >= 1 if isinstance(samples, int) else False),
                           ("samples_per_job", per_job, per_job >= 1 if isinstance(per_job, int) else False),
                           ("checkpoint_every", every, every >= 0 if isinstance(every, int) else False)):
        if not ok or isinstance(value, bool):
            raise ParameterError(f"campaign.{key}", "an integer >= 0" if key == "checkpoint_every" else "a positive integer",
                                 value)
    base = {k.replace("-", "_"): v for k, v in campaign.get("base", {}).items()}
    grid = {k.replace("-", "_"): v for k, v in campaign.get("grid", {}).items()}
    keys = sorted(grid)
    jobs = []
    overrides = campaign.get("override", [])
    for point in itertools.product(*(grid[k] for k in keys)):
        at = dict(zip(keys, point))
        values = dict(base, **at)
        strain = None
        size = per_job
        for o in overrides:
            if _matches(o["where"], at):
                values.update({k.replace("-", "_"): v for k, v in o.get("set", {}).items()})
                strain = o.get("strain_estimate", strain)
                size = o.get("samples_per_job", size)
        label = "_".join(f"{k}{_label_value(v)}" for k, v in zip(keys, point))
        for j in range(math.ceil(samples / size)):
            first = j * size
            count = min(size, samples - first)
            params = Params(**values, samples=count, first_sample=first)
            stem = f"{name}_{label}_s{first:05d}" if label else f"{name}_s{first:05d}"
            jobs.append(Job(name=stem, params=params, path=out / f"{stem}.h5", checkpoint_every=every,
                            strain_estimate=strain, checkpoint_seconds=float(seconds)))
    # two jobs in one file: the second would find the first's and skip
    twice = sorted(n for n, c in collections.Counter(j.name for j in jobs).items() if c > 1)
    if twice:
        raise ParameterError("grid", "values that give every job its own name (a value listed twice?)",
                             ", ".join(twice[:3]) + (" ..." if len(twice) > 3 else ""))
    return jobs


def _label_value(v) -> str:
    """A grid value in a job name: ``%g`` (short, as the names have always been) unless that
    loses digits (seed 20240101 is 2.02401e+07 there), then exact (``repr``)."""
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return str(v)
    short = f"{v:g}"
    return short if float(short) == v else repr(v)


def select_jobs(jobs: list[Job], patterns: str, source: str) -> list[Job]:
    """The jobs whose names match one of the comma-separated shell ``patterns`` (``--jobs``), in
    campaign order; a pattern that matches nothing is an error (a typo would silently drop part
    of the slice), ``source`` naming the campaign in its message."""
    import fnmatch

    pats = [x.strip() for x in patterns.split(",") if x.strip()]
    unmatched = [pat for pat in pats if not any(fnmatch.fnmatchcase(j.name, pat) for j in jobs)]
    if unmatched or not pats:
        raise ParameterError("--jobs", f"patterns that each match a job of {source}", ", ".join(unmatched) or patterns)
    return [j for j in jobs if any(fnmatch.fnmatchcase(j.name, pat) for pat in pats)]


def estimate_cell_steps(job: Job, *, strain: float = 0.03, _omega_cache={}) -> float:
    """Rough cost of a job in cell-steps: N ~ pi R^2 cells per realisation times the steps to reach
    ``strain`` (the shrinkage at which d_max is typically reached: about 0.03 at d = 0.4 with
    the default thresholds) at dt = c_dt / omega_max of one lattice of that (R, delta, adhesion)."""
    from .lattice import build_lattice
    from .timestep import omega_max_bound

    p = job.params
    if p.dt is not None:
        dt = p.dt
    else:
        key = (p.radius, p.delta, p.adhesion)
        if key not in _omega_cache:
            lat = build_lattice(p.radius, delta=p.delta, seed=0)
            _omega_cache[key] = omega_max_bound(lat, p.adhesion * lat.mean_beam_stiffness)
        dt = p.c_dt / _omega_cache[key]
    steps = min(strain, p.eps_max) / (p.rate * dt)
    return math.pi * p.radius**2 * p.samples * steps


def is_complete(path: Path) -> bool:
    """Whether a run file exists and says it is complete."""
    from .io import RunFileError, open_run

    try:
        with open_run(path):
            return True
    except RunFileError:
        return False


def stale_reason(job: Job) -> str | None:
    """For a finished job file made with other parameters than the job's (an edited campaign, an
    override added later) or another version of the dynamic solver (``DYNAMIC_SOLVER_VERSION``):
    which ones differ; None if they agree or the file is not finished. The device and the chunk
    length do not count (they do not change the physics)."""
    import json

    from .io import RunFileError, open_run

    try:
        with open_run(job.path) as f:
            saved = json.loads(f.attrs["params_json"])
            # the dynamic solver's version, for files of the dynamic solver
            recorded = ({"solver_version": f.attrs.get("solver_version")}
                        if f.attrs.get("mode", "simulation") == "simulation" else {})
    except (RunFileError, KeyError):
        return None
    differ = job.params.differences(saved, **recorded)
    return describe_differences(differ, there="in the file", here="in the campaign") or None


def done_elsewhere(jobs: list[Job], places) -> dict[str, tuple[Path, str]]:
    """For ``--dry-run --done``: the jobs whose runs have statistics in ``places`` (statistics files,
    or folders whose ``*_stats.h5`` count), i.e. that ran on a machine whose run files are gone.

    A statistics file covers a job when its sources (``sources_json``, or ``source`` in older
    files) name the job's run file (``analyze`` of the run, or of its lean file, which keeps the
    name; ``pool`` keeps its members' sources), it holds the job's realisations (by lattice seed;
    those it left out as diverged count as held; files without seeds by their saved batch), it is
    of a simulation and its system is the job's: the parameters but the realisation batch, device
    and chunk length, and the dynamic solver's version where the file records it (statistics
    written since 2026-12-24; older ones cannot tell). Returns {job name: (statistics file, ''
    or why the file does not cover the job, in words)}; where several files name a job, one that
    covers it wins over one that does not, whatever their order."""
    from .analysis.load import JOB_PARAMS
    from .analysis.stats import STATS_FORMAT
    from .io import RunFileError, attr_text, open_checked
    from .run import lattice_seed

    files = []
    for place in map(Path, places):
        if place.is_dir():
            files += sorted(place.glob("*_stats.h5"))
        elif place.is_file():
            files.append(place)
        else:
            raise ParameterError("--done", "statistics files or folders of them", str(place))
    by_name = {j.path.name: j for j in jobs}
    out = {}
    for path in files:
        try:
            with open_checked(path, STATS_FORMAT, "statistics") as f:
                a = f.attrs
                sources = (json.loads(attr_text(a["sources_json"])) if "sources_json" in a
                           else [attr_text(a["source"])] if "source" in a else [])
                saved = json.loads(attr_text(a.get("params_json", "{}")))
                mode = attr_text(a.get("source_mode", "simulation"))
                version = {"solver_version": a["solver_version"]} if "solver_version" in a else {}
                excluded = json.loads(attr_text(a.get("excluded_json", "[]")))
                per = f.get("per_realisation")
                seeds = ({int(x) for x in per["lattice_seed"][()]}
                         if per is not None and "lattice_seed" in per else None)
        except (RunFileError, ValueError, KeyError) as err:
            raise ParameterError("--done", "readable statistics files", f"{path}: {err}") from None
        if not isinstance(sources, list) or not all(isinstance(x, str) for x in sources):
            raise ParameterError("--done", "statistics files whose sources_json is a list of paths", str(path))
        for source in sources:
            job = by_name.get(Path(source).name)
            if job is None:
                continue
            p = job.params
            why = []
            if mode != "simulation":
                why.append(f"mode {mode!r}")
            differ = {k: v for k, v in p.differences(saved, **version).items() if k not in JOB_PARAMS}
            if differ:
                why.append(describe_differences(differ, there="there", here="in the campaign"))
            if seeds is not None:
                # a pooled file names its diverged realisations "source:name", a single run's "name"
                left_out = sum(1 for e in excluded
                               if len(sources) == 1 or Path(str(e).rpartition(":")[0]).name == Path(source).name)
                wanted = {lattice_seed(p.seed, p.first_sample + k) for k in range(p.samples)}
                missing = len(wanted - seeds) - left_out
            else:  # an older file: its saved batch, if it is one run's
                first, count = int(saved.get("first_sample", 0)), int(saved.get("samples", 0))
                held = len(sources) > 1 or (first <= p.first_sample and p.first_sample + p.samples <= first + count)
                missing = 0 if held else p.samples
            if missing > 0:
                why.append(f"{missing} of the job's {p.samples} realisations missing")
            reason = "; ".join(why)
            if job.name not in out or (out[job.name][1] and not reason):
                out[job.name] = (path, reason)
    return out


def run_job(job: Job, stop=None) -> dict:
    """Run (or resume, or skip) one job on this worker; returns what happened. ``stop``: as for
    ``run_ensemble`` (a job stopped raises ``RunStopped``, its checkpoint saved)."""
    from .run import checkpoint_path, run_ensemble

    if is_complete(job.path):
        return {"job": job.name, "status": "skipped"}
    params = job.params
    if params.device == "cuda":
        params = params.replace(device=_worker_cuda_device())
    job.path.parent.mkdir(parents=True, exist_ok=True)
    resume = checkpoint_path(job.path).is_file()
    started = time.time()
    summary = run_ensemble(params, job.path, progress=False, checkpoint_every=job.checkpoint_every,
                           checkpoint_seconds=job.checkpoint_seconds, resume=resume, stop=stop)
    finished = time.time()
    # wall_time, solve_time and cell_steps are this call's (a resumed job's earlier attempts are
    # in run_wall_time and run_cell_steps, the whole run's: the dry run rates a resumed job by
    # those, since this call's part is the tail, few realisations still running, and the set-up);
    # the parameters tell the dry run which job of a later campaign file this was (names repeat
    # when a job's size or parameters change)
    return {"job": job.name, "status": "resumed" if resume else "ran", "wall_time": finished - started,
            "run_wall_time": summary.wall_time, "run_cell_steps": round(summary.cell_steps),
            "solve_time": summary.solve_time,
            "cell_steps": round(summary.cell_steps_per_second * summary.solve_time),
            "device": params.device, "worker": _worker_name(), "started": started, "finished": finished,
            "params": params.to_dict(), "solver_version": DYNAMIC_SOLVER_VERSION}


def _worker_name() -> str:
    try:
        from distributed import get_worker

        return str(get_worker().name)
    except (ImportError, ValueError):
        return "main"  # not on a Dask worker: --serial


def _worker_cuda_device() -> str:
    """The GPU of this worker for a job with device "cuda": cuda:0 where the process sees one GPU
    (a worker pinned by CUDA_VISIBLE_DEVICES, as dask-cuda does, or a one-GPU machine), else
    cuda:k for the worker named k (the LocalCluster of run_sweep), modulo the GPUs seen; a worker
    whose name is not an integer gets cuda:0."""
    import warp as wp

    from .device import init_warp

    init_warp()
    return cuda_device_for(_worker_name(), wp.get_cuda_device_count())


def cuda_device_for(worker_name: str, gpus: int) -> str:
    """See :func:`_worker_cuda_device` (pure, for tests)."""
    try:
        index = int(worker_name)
    except ValueError:
        index = 0
    return f"cuda:{index % gpus}" if gpus > 1 else "cuda:0"


def sweep_timing(records: list[dict], started: float, finished: float, workers: list[str]) -> dict:
    """Where a sweep's time went, from its job records (``run_job``'s, with host clock times) and
    the sweep's own start and end: the makespan; cell-steps per second in all and per worker; per
    worker its jobs, busy time (the sum of its jobs' wall times) and busy fraction of the makespan,
    idle time before its first job (cluster and worker start-up, scheduling) and after its last
    (load imbalance at the end). A worker that ran no job counts as idle throughout; the attempts
    of a job that failed (and its retries) count as idle time too. The times are the workers' host
    clocks: on a scheduler spanning several hosts, clock offsets go into the idle times."""
    makespan = finished - started
    ran = [r for r in records if r["status"] in ("ran", "resumed")]
    per = {}
    for name in list(workers) + [str(r["worker"]) for r in ran if str(r["worker"]) not in workers]:
        mine = [r for r in ran if str(r["worker"]) == name]
        busy = sum(r["wall_time"] for r in mine)
        per[name] = {
            "jobs": len(mine), "devices": sorted({r["device"] for r in mine}), "busy_time": busy,
            "busy_fraction": busy / makespan if makespan > 0 else float("nan"),
            "cell_steps": sum(r["cell_steps"] for r in mine),
            "idle_before_first": (min(r["started"] for r in mine) - started) if mine else makespan,
            "idle_after_last": (finished - max(r["finished"] for r in mine)) if mine else makespan,
        }
    cell_steps = sum(r["cell_steps"] for r in ran)
    n = max(1, len(per))
    return {
        "started": started, "finished": finished, "makespan": makespan, "workers": n,
        "jobs_run": len(ran), "jobs_skipped": sum(r["status"] == "skipped" for r in records),
        "jobs_failed": sum(r["status"] == "failed" for r in records),
        "cell_steps": cell_steps,
        "cell_steps_per_second": cell_steps / makespan if makespan > 0 else float("nan"),
        "cell_steps_per_second_per_worker": cell_steps / makespan / n if makespan > 0 else float("nan"),
        "mean_busy_fraction": sum(w["busy_fraction"] for w in per.values()) / n,
        "per_worker": per,
    }


def earlier_records(path) -> list[dict]:
    """What an existing record file holds of earlier sweeps: the records of its jobs that ran,
    resumed, failed or were stopped, and its own ``earlier`` ones (a rerun into the same file keeps them, where
    it used to overwrite them with 'skipped'); [] without a readable file."""
    try:
        data = json.loads(Path(path).read_text())
    except (OSError, ValueError):
        return []
    if not isinstance(data, dict):
        return []
    return list(data.get("earlier", [])) + [r for r in data.get("records", []) if r.get("status") != "skipped"]


def _write_record(path, jobs, records, started, finished, workers, mode, earlier=()) -> None:
    """The sweep's record (``--record``): its jobs, what each did and where the time went.
    Written again after every job, so a sweep that is killed keeps the records of its finished
    jobs; ``pending`` names the jobs without a record yet (empty once the sweep has ended), and
    the timing then runs to the end of the last job recorded. ``earlier``: the records of
    earlier sweeps into the same file (``earlier_records``), kept beside this one's, outside its
    timing."""
    from . import __version__

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    recorded = {r["job"] for r in records if r.get("status") != "stopped"}  # a stopped job is still to finish
    data = {"mode": mode, "version": __version__, "jobs": [j.name for j in jobs],
            "pending": [j.name for j in jobs if j.name not in recorded], "records": records,
            "timing": sweep_timing(records, started, finished, workers), "earlier": list(earlier)}
    from .io import atomic_write_text

    atomic_write_text(path, json.dumps(data, indent=1) + "\n")


def _refuse_stale(jobs: list[Job]) -> None:
    stale = [(job, why) for job in jobs if (why := stale_reason(job))]
    if stale:  # skipping them would pass old results off as the campaign's
        listed = "; ".join(f"{job.path.name}: {why}" for job, why in stale[:5])
        more = f" (and {len(stale) - 5} more)" if len(stale) > 5 else ""
        raise ParameterError("campaign", "finished job files made with the campaign's parameters "
                             f"(move them away, or restore the campaign): {listed}{more}")


def run_serial(jobs: list[Job], *, progress: bool = True, record=None) -> list[dict]:
    """Run the jobs that are not finished one after another in this process, without Dask (on
    one GPU, ``cuda`` meaning ``cuda:0``, or on the CPU); returns one record per job. A failed
    job is recorded and the next one runs (no retries, unlike the Dask path's three); an
    interrupted one resumes from its checkpoint when the sweep is started again. ``record``: a
    JSON file for the records and :func:`sweep_timing`, written after every job (so a killed sweep
    keeps what it did), not written when nothing was left to run.

    SIGTERM or SIGINT (``timeout``, Ctrl-C) stops the sweep at the end of the running job's chunk
    (``run.stop_on_signals``): that job's state goes to its checkpoint, it is recorded as
    "stopped" (and stays pending, its checkpoint named without its folder), the record is written
    and ``RunStopped`` raised; a signal between jobs stops the sweep before the next one."""
    from tqdm.auto import tqdm

    from .run import RunStopped, stop_on_signals

    started = time.time()
    _refuse_stale(jobs)
    todo = [job for job in jobs if not is_complete(job.path)]
    records = [{"job": job.name, "status": "skipped"} for job in jobs if job not in todo]
    earlier = earlier_records(record) if record is not None else []
    failed = 0
    with stop_on_signals() as stop, tqdm(total=len(todo), unit="job", disable=not progress) as bar:
        for job in todo:
            if stop():  # asked between two jobs
                raise RunStopped(None, stop.reason)
            begun = time.time()
            try:
                records.append(run_job(job, stop=stop))
            except RunStopped as exc:
                now = time.time()
                records.append({"job": job.name, "status": "stopped", "reason": exc.reason, "started": begun,
                                "finished": now, "wall_time": now - begun,
                                # its name (it lies beside the job's run file): a record names no folder of
                                # the machine, so that it can be kept with the results; no cell-steps: not a rate
                                "checkpoint": Path(exc.checkpoint).name, "worker": "main"})
                if record is not None:
                    _write_record(record, jobs, records, started, time.time(), ["main"], "serial", earlier)
                raise
            except Exception as exc:  # noqa: BLE001 - a failed job is reported, the sweep goes on
                failed += 1
                records.append({"job": job.name, "status": "failed", "error": f"{type(exc).__name__}: {exc}"})
            bar.update(1)
            bar.set_postfix(done=bar.n - failed, failed=failed)
            if record is not None:  # after every job (with nothing to run, an earlier record stays)
                _write_record(record, jobs, records, started, time.time(), ["main"], "serial", earlier)
    return records


def local_cluster(n_workers: int):
    """A LocalCluster of ``n_workers`` single-threaded worker processes, without a dashboard.

    The scheduler still serves HTTP (health checks, metrics), by default on port 8787, and warns when
    that port is taken, as by a second sweep on the same machine; a free loopback port avoids both.
    """
    from distributed import LocalCluster

    return LocalCluster(n_workers=n_workers, threads_per_worker=1, processes=True, dashboard_address=None,
                        scheduler_kwargs={"dashboard_address": "127.0.0.1:0"})


def run_sweep(jobs: list[Job], *, scheduler: str | None = None, workers: int | None = None,
              device_count: int | None = None, progress: bool = True, retries: int = 3,
              record=None) -> list[dict]:
    """Run the jobs that are not finished on a dask.distributed cluster; returns one record per job.

    Without ``scheduler`` a LocalCluster is started: one worker per GPU when the jobs use CUDA
    (``device_count`` of them, cuda:0 to cuda:N-1; default: every GPU Warp sees), else
    ``workers`` CPU workers (default 2). ``record``: a JSON file for the records and
    :func:`sweep_timing` (the makespan counts from this call, cluster start-up included), written
    after every job (so a killed sweep keeps what it did); not written when every job was already
    finished.
    """
    from distributed import Client, as_completed
    from tqdm.auto import tqdm

    started = time.time()
    _refuse_stale(jobs)
    todo = [job for job in jobs if not is_complete(job.path)]
    records = [{"job": job.name, "status": "skipped"} for job in jobs if job not in todo]
    earlier = earlier_records(record) if record is not None else []
    if not todo:
        return records
    cluster = None
    if scheduler is None:
        uses_cuda = any(job.params.device.startswith("cuda") for job in todo)
        if uses_cuda:
            from .device import available_devices

            gpus = sum(d.startswith("cuda") for d in available_devices())
            if device_count is not None and not 1 <= device_count <= gpus:
                seen = f"1 to the {gpus} GPU(s) Warp sees" if gpus else "a GPU, and Warp sees none here"
                raise ParameterError("--gpus", seen, device_count)
            device_count = device_count or max(1, gpus)
            if workers is not None:
                raise ParameterError("--workers", "CPU jobs only: CUDA jobs get one worker per GPU (size them with "
                                     "--gpus)", workers)
        elif device_count is not None:
            raise ParameterError("--gpus", "CUDA jobs only: these run on the CPU (size them with --workers)",
                                 device_count)
        n = device_count if uses_cuda else (workers or 2)
        cluster = local_cluster(n)
        client = Client(cluster)
    else:
        client = Client(scheduler)
    try:
        if cluster is not None:
            client.wait_for_workers(n)
        names = sorted(str(w.get("name")) for w in client.scheduler_info(n_workers=-1)["workers"].values())
        futures = {client.submit(run_job, job, key=f"job-{job.name}", retries=retries, pure=False): job
                   for job in todo}
        failed = 0
        bar = tqdm(total=len(todo), unit="job", disable=not progress)
        for future in as_completed(futures):
            job = futures[future]
            try:
                records.append(future.result())
            except Exception as exc:  # noqa: BLE001 - a failed job is reported, the sweep goes on
                failed += 1
                records.append({"job": job.name, "status": "failed", "error": f"{type(exc).__name__}: {exc}"})
            done = len(records) - (len(jobs) - len(todo))
            running = sum(len(tasks) for tasks in client.processing().values())
            bar.update(1)
            bar.set_postfix(done=done - failed, running=running, queued=len(todo) - done - running, failed=failed)
            if record is not None:
                _write_record(record, jobs, records, started, time.time(), names, "dask", earlier)
        bar.close()
        finished = time.time()
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
    if record is not None:
        _write_record(record, jobs, records, started, finished, names, "dask", earlier)
    return records
