"""Run parameters: one validated, immutable record that is written with every result.

Every field is a number, string or tuple, so a run is fully described by ``asdict(params)`` and
can be redone from the attributes of its HDF5 file. Defaults are those documented in README.md
("Default parameters"); the breaking thresholds and the rate are provisional until the
calibration study (issue 6) fixes them; the disorder delta = 1 was chosen for isotropic crack
patterns (docs/validation.md).
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

__all__ = ["Params", "ParameterError", "load_config"]


class ParameterError(ValueError):
    """A parameter is outside its accepted range; the message names it and the range."""

    def __init__(self, name: str, accepted: str, value=None):
        self.name = name
        self.accepted = accepted
        got = "" if value is None else f" (got {value!r})"
        super().__init__(f"{name}: must be {accepted}{got}")


# The dynamic solver's version, recorded in run files and checkpoints: bump it with any change to
# the kernels, the lattice or the integrator that changes results, so that finished job files
# and checkpoints of the older code are refused as stale instead of reused or resumed. Files
# written before it was recorded count as version 1.
DYNAMIC_SOLVER_VERSION = 1
_NOT_COMPARED = object()  # Params.differences without a solver version


@dataclass(frozen=True)
class Params:
    """Parameters of one ensemble run (MODEL.md units: a = h = rho = E = 1).

    Attributes:
        radius: Sample radius R in lattice spacings.
        samples: Number K of disorder realisations, batched side by side.
        seed: Base seed; realisation r uses the lattice seed derived from (seed, r).
        first_sample: Index of the first realisation, so an ensemble can be split into jobs
            whose realisations are identical to those of one big run.
        delta: Voronoi disorder, side of the square the base points are drawn in (0 < delta <= 1).
        adhesion: Substrate stiffness relative to the mean beam stiffness, D_s / <D_b>.
        eps_th: Stretching threshold of the breaking rule.
        theta_th: Bending threshold of the breaking rule (radians).
        rate: Shrinking rate s (strain per unit time).
        hold_steps: Loading protocol. 0: constant rate, l(t) = l0 (1 - s t) (the paper's). n > 0:
            the shrinkage is held while a beam broke within the last n steps, so avalanches run
            at fixed l (MODEL.md 5; to be validated against slow constant-rate loading).
        preload: 0, or start each realisation from the static elastic equilibrium at this
            fraction (0 < f < 1) of its first-break strain (MODEL.md 5; 0.9 validated at R = 15,
            docs/validation.md; not yet at R = 60, so off by default).
        dt: Time step; ``None`` chooses dt = c_dt / omega_max per realisation.
        c_dt: Safety factor of the automatic time step, at most 0.3: undamped Gear-6 grows beyond
            omega dt ~ 0.313 (``timestep.gear_stability_limit``), and omega_max is an upper bound.
            The default 0.2 is validated by halving: at R = 60, K = 20 the curves and d_c of
            c_dt 0.1 and 0.2 agree at adhesion 1e-3, 0.08 and 5 (docs/validation.md, item 1);
            0.3 passes at 0.08 and 5 too (not finished at 1e-3), but leaves less margin to the
            limit for contacts, which the bound of omega_max does not include.
        damping: gamma in f = -gamma m v, tau = -gamma J omega. The default 0.1 damps for stability
            and keeps crack growth inertial, as in the paper; at R = 60 heavier damping (1.6) makes
            the results depend on the loading rate (docs/validation.md).
        contact_modulus: E_c of the overlap repulsion E_c A_ov / l0.
        contact_outlines: The polygons whose overlap the contact measures: "shrunk" (the default:
            the rest outlines scaled by 1 - eps_s about their centroids, the outlines of the shrunk
            material, so the faces of a broken beam touch when the cells are at its natural length
            l(t)) or "rest" (the cells' rest outlines throughout the run: the earlier default, and
            what every file without this field ran with). With "rest" a beam that breaks in tension once
            eps_s > eps_th / (1 + eps_th) is replaced at once by a push of about D_b l0 (eps_s - eps),
            and pieces that the paper calls "independent of each other" press on their neighbours:
            docs/validation.md, "Contact outlines".
        d_max: A realisation stops when its damage reaches this value.
        eps_max: ... or when its shrinkage strain reaches this value.
        snapshot_damages: Damage values at which the state of every realisation is saved.
        compression_breaks: If true, compressive strain also enters the breaking rule.
        breaking: If false, no beam breaks (elastic runs).
        precision: "float32" (default, displacement formulation) or "float64".
        device: Warp device, "cpu" or "cuda:N".
        chunk_steps: Steps per captured CUDA graph / between host reads of the counters.
        on_divergence: "stop-realisation" (the others go on) or "stop-run" when a realisation's
            state becomes non-finite or absurd; either way every result so far is written.
    """

    radius: float = 15.0
    samples: int = 4
    seed: int = 0
    first_sample: int = 0
    delta: float = 1.0
    adhesion: float = 0.08
    eps_th: float = 0.01
    theta_th: float = 0.05
    rate: float = 1e-5
    hold_steps: int = 0
    preload: float = 0.0
    dt: float | None = None
    c_dt: float = 0.2
    damping: float = 0.1
    contact_modulus: float = 1.0
    contact_outlines: str = "shrunk"
    d_max: float = 0.4
    eps_max: float = 0.3
    snapshot_damages: tuple[float, ...] = field(default=(0.1, 0.2))
    compression_breaks: bool = False
    breaking: bool = True
    precision: str = "float32"
    device: str = "cpu"
    chunk_steps: int = 500
    on_divergence: str = "stop-realisation"

    def __post_init__(self):
        damages = self.snapshot_damages
        if isinstance(damages, (str, bytes)) or not hasattr(damages, "__iter__"):
            raise ParameterError("snapshot_damages", "a list of numbers in (0, 1]", damages)
        for d in damages:
            _check_real(d, "snapshot_damages", "a list of numbers in (0, 1]", lambda v: 0 < v <= 1)
        object.__setattr__(self, "snapshot_damages", tuple(float(d) for d in damages))
        _check_real(self.radius, "radius", "a number > 0", lambda v: v > 0)
        _check_int(self.samples, "samples", "an integer >= 1", lambda v: v >= 1)
        _check_int(self.seed, "seed", "an integer >= 0", lambda v: v >= 0)
        _check_int(self.first_sample, "first_sample", "an integer >= 0", lambda v: v >= 0)
        _check_real(self.delta, "delta", "in (0, 1]", lambda v: 0 < v <= 1)
        _check_real(self.adhesion, "adhesion", "a number > 0", lambda v: v > 0)
        _check_real(self.eps_th, "eps_th", "in (0, 1)", lambda v: 0 < v < 1)
        _check_real(self.theta_th, "theta_th", "a number > 0", lambda v: v > 0)
        _check_real(self.rate, "rate", "a number > 0", lambda v: v > 0)
        _check_int(self.hold_steps, "hold_steps", "an integer >= 0", lambda v: v >= 0)
        _check_real(self.preload, "preload", "0 (off) or a fraction in (0, 1)", lambda v: 0 <= v < 1)
        if self.dt is not None:
            _check_real(self.dt, "dt", "a number > 0 (or omitted for automatic)", lambda v: v > 0)
        _check_real(self.c_dt, "c_dt", "in (0, 0.3]", lambda v: 0 < v <= 0.3)
        _check_real(self.damping, "damping", "a number >= 0", lambda v: v >= 0)
        _check_real(self.contact_modulus, "contact_modulus", "a number >= 0", lambda v: v >= 0)
        if self.contact_outlines not in CONTACT_OUTLINES:
            raise ParameterError("contact_outlines", " or ".join(f"'{v}'" for v in CONTACT_OUTLINES),
                                 self.contact_outlines)
        _check_real(self.d_max, "d_max", "in (0, 1]", lambda v: 0 < v <= 1)
        _check_real(self.eps_max, "eps_max", "in (0, 1)", lambda v: 0 < v < 1)
        for name in ("compression_breaks", "breaking"):
            if not isinstance(getattr(self, name), bool):
                raise ParameterError(name, "true or false", getattr(self, name))
        if self.precision not in ("float32", "float64"):
            raise ParameterError("precision", "'float32' or 'float64'", self.precision)
        if not isinstance(self.device, str) or not (
            self.device == "cpu" or self.device == "cuda" or self.device.startswith("cuda:")
        ):
            raise ParameterError("device", "'cpu' or 'cuda:N'", self.device)
        _check_int(self.chunk_steps, "chunk_steps", "an integer >= 1", lambda v: v >= 1)
        if self.on_divergence not in ("stop-realisation", "stop-run"):
            raise ParameterError("on_divergence", "'stop-realisation' or 'stop-run'", self.on_divergence)

    def replace(self, **changes) -> Params:
        """A copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    # fields that do not change the physics: a run may resume or be reused on another device or
    # with other chunks
    NEUTRAL = ("device", "chunk_steps")

    def differences(self, saved: dict, *, solver_version=_NOT_COMPARED) -> dict:
        """Fields (other than ``NEUTRAL``) in which ``saved``, a ``to_dict()`` stored as JSON, differs
        from these parameters: {name: (saved value, this value)}. ``solver_version``, if given: the
        dynamic solver's version recorded beside ``saved`` (None where none was recorded: files
        written before it was, version 1); it adds ``solver_version`` when it is not
        ``DYNAMIC_SOLVER_VERSION``."""
        import json

        own = json.loads(json.dumps(self.to_dict()))
        saved = saved_params(saved)  # a file from before a field existed meant its old behaviour
        out = {k: (saved.get(k), own.get(k)) for k in sorted(saved.keys() | own.keys())
               if k not in self.NEUTRAL and saved.get(k) != own.get(k)}
        if solver_version is not _NOT_COMPARED:
            made = 1 if solver_version is None else int(solver_version)
            if made != DYNAMIC_SOLVER_VERSION:
                out["solver_version"] = (made, DYNAMIC_SOLVER_VERSION)
        return out


def describe_differences(diff: dict, *, there: str = "there", here: str = "here") -> str:
    """``Params.differences`` in words: 'name A there, B here, ...' ('' for none)."""
    return ", ".join(f"{k} {a!r} {there}, {b!r} {here}" for k, (a, b) in diff.items())


CONTACT_OUTLINES = ("rest", "shrunk")

# Fields added after files were first written, with the value that such a file's runs used:
# ``differences`` and ``saved_params`` read an absent field as this, whatever the default is now.
ADDED_FIELDS = {"contact_outlines": "rest"}


def saved_params(saved: dict) -> dict:
    """A stored ``to_dict()`` (run file, checkpoint) with the fields it predates filled in as its
    run had them (``ADDED_FIELDS``), ready for ``Params(**...)``."""
    return {**ADDED_FIELDS, **saved}


def _check_real(value, name, accepted, ok):
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ParameterError(name, accepted, value)
    if not math.isfinite(value) or not ok(value):
        raise ParameterError(name, accepted, value)


def _check_int(value, name, accepted, ok):
    if isinstance(value, bool) or not isinstance(value, int) or not ok(value):
        raise ParameterError(name, accepted, value)


PARAM_NAMES = tuple(f.name for f in dataclasses.fields(Params))


def read_toml(path, name: str) -> dict:
    """Parse a TOML file; an unreadable or malformed one raises ParameterError for ``name``."""
    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh)
    except OSError as exc:
        raise ParameterError(name, "a readable TOML file", f"{path}: {exc.strerror}") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ParameterError(name, "a valid UTF-8 TOML file", f"{path}: {exc}") from None


def load_config(path: str | Path) -> dict:
    """Read a TOML file of parameters (keys as in :class:`Params`, dashes allowed for underscores).

    The keys may sit at top level or in a ``[run]`` table. Raises ParameterError for an
    unreadable file or unknown key.
    """
    data = read_toml(path, "config")
    if "run" in data and isinstance(data["run"], dict):
        data = {**{k: v for k, v in data.items() if k != "run"}, **data["run"]}
    config = {}
    for key, value in data.items():
        name = key.replace("-", "_")
        if name not in PARAM_NAMES:
            raise ParameterError("config", f"keys among {', '.join(PARAM_NAMES)}", key)
        config[name] = value
    return config
