"""Small builders shared by the tests."""

import contextlib
import io
import runpy
from pathlib import Path

import numpy as np

from shrinkwarp.lattice import build_lattice
from shrinkwarp.model import build_model
from shrinkwarp.params import Params
from shrinkwarp.quasistatic import _one as _quasistatic_one
from shrinkwarp.run import StopRequest
from shrinkwarp.solver import Solver


def make_solver(radius=4.0, *, samples=1, seeds=None, device="cpu", step_cells_max_registers=None,
                contact_forces_max_registers=None, screen_contacts=True, **params):
    """A Solver over ``samples`` small lattices (seeds 0, 1, ... unless given)."""
    params.setdefault("snapshot_damages", ())
    params.setdefault("delta", 0.5)  # the geometry the hand-made test configurations were chosen on
    p = Params(radius=radius, samples=samples, device=device, **params)
    seeds = list(range(samples)) if seeds is None else seeds
    lattices = [build_lattice(radius, delta=p.delta, seed=s) for s in seeds]
    return Solver(build_model(lattices, p), step_cells_max_registers=step_cells_max_registers,
                  contact_forces_max_registers=contact_forces_max_registers, screen_contacts=screen_contacts)


class StopAtChunk(StopRequest):
    """A stop request as a SIGTERM arriving during chunk ``chunk``: ``asked`` counts the chunk ends
    at which the run asked, and from the ``chunk``-th on the request is set."""

    def __init__(self, chunk: int):
        super().__init__()
        self.chunk, self.asked = chunk, 0

    def __call__(self) -> bool:
        self.asked += 1
        if self.asked == self.chunk:
            self.reason = "SIGTERM"
        return super().__call__()


def beam_vectors(solver):
    """Host float64 copies of the static beam arrays of a solver's model."""
    m = solver.model
    cells = m.beam_cells.numpy().astype(np.int64)
    centroid = np.concatenate([lat.cell_centroid for lat in m.lattices])
    r0 = centroid[cells[:, 1]] - centroid[cells[:, 0]]
    width = np.concatenate([lat.beam_width for lat in m.lattices])
    return cells, centroid, r0, np.linalg.norm(r0, axis=1), width


def set_state(solver, u, phi, *, load_step=0, velocity=None, omega=None):
    """Put displacements/rotations (and velocities) into the solver's state at a given load step."""
    m = solver.model
    dt = np.repeat([s.dt for s in m.samples], [s.num_cells for s in m.samples])
    solver.state.set_configuration(u, phi, velocity, omega, dt)
    solver.state.sample_load_step.assign(np.full(m.num_samples, load_step, dtype=np.int32))


def strain_at(solver, load_step):
    """Shrinkage strain of sample 0 after ``load_step`` loading steps."""
    info = solver.model.samples[0]
    return solver.model.params.rate * info.dt * load_step


def quasistatic_one_failing_once(*args):
    """``shrinkwarp.quasistatic._one`` that raises in the first call of any process (a flag file).

    For the worker-failure test: picklable by reference, so a process pool can run it; the file
    named by ``SW_TEST_FAIL_FLAG`` is created atomically by the call that fails, and every call
    that computes a realisation appends a line to the file named by ``SW_TEST_CALL_LOG``.
    """
    import os

    try:
        os.close(os.open(os.environ["SW_TEST_FAIL_FLAG"], os.O_CREAT | os.O_EXCL))
    except FileExistsError:
        with open(os.environ["SW_TEST_CALL_LOG"], "a") as log:
            log.write(f"{os.getpid()}\n")
        return _quasistatic_one(*args)
    raise RuntimeError("injected failure of one realisation")


MAKE_FIGURES_SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "make_figures.py"
MAKE_FIGURES = runpy.run_path(str(MAKE_FIGURES_SCRIPT))  # the script's functions, without running main


def make_figures(argv):
    """Run scripts/make_figures.py's main on ``argv``: (exit status, stdout, stderr)."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = MAKE_FIGURES["main"]([str(a) for a in argv])
    return rc, out.getvalue(), err.getvalue()
