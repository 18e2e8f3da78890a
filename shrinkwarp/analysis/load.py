"""Reading run files for analysis: the fragment history of every realisation."""

from __future__ import annotations

import json
from dataclasses import dataclass

import numpy as np

from ..io import RunFileError, open_run
from .fragments import FragmentHistory, fragment_history

__all__ = ["RunData", "load_run"]


@dataclass
class RunData:
    """What the analysis needs from a run file.

    Attributes:
        path: the file.
        attrs: root attributes (parameters, mode, versions), params_json decoded into ``params``.
        params: the run's parameters as a dict.
        histories: one FragmentHistory per realisation, in file order.
        realisations: per realisation, its attributes and the arrays the pictures need
            (beam_cells, cell_area, break order and the lattice group name).
        excluded: names of realisations left out because they diverged (their states after the
            divergence mean nothing).
    """

    path: str
    attrs: dict
    params: dict
    histories: list[FragmentHistory]
    realisations: list[dict]
    excluded: list[str]


def _read(group, name, path):
    if name not in group:
        raise RunFileError(f"{path}: {group.name}/{name} is missing (truncated or foreign file)")
    return group[name][()]


def load_run(path) -> RunData:
    """Open a complete run file and build the fragment history of every realisation.

    Raises RunFileError with a one-line reason for a missing, foreign, unfinished or malformed file.
    """
    with open_run(path) as f:
        attrs = {k: (v.item() if hasattr(v, "item") and np.ndim(v) == 0 else v) for k, v in f.attrs.items()}
        try:
            params = json.loads(attrs.get("params_json", "{}"))
        except json.JSONDecodeError:
            raise RunFileError(f"{path}: params_json is not valid JSON") from None
        if "realisations" not in f or len(f["realisations"]) == 0:
            raise RunFileError(f"{path}: the file holds no realisations")
        histories, realisations, excluded = [], [], []
        for name in sorted(f["realisations"]):
            g = f["realisations"][name]
            if g.attrs.get("stop_reason") == "diverged":
                excluded.append(name)
                continue
            for sub in ("lattice", "breaks"):
                if sub not in g:
                    raise RunFileError(f"{path}: {g.name}/{sub} is missing (truncated or foreign file)")
            beam_cells = _read(g["lattice"], "beam_cells", path)
            cell_area = _read(g["lattice"], "cell_area", path)
            order = _read(g["breaks"], "beam", path)
            try:
                history = fragment_history(beam_cells, cell_area, order)
            except (ValueError, IndexError) as exc:
                raise RunFileError(f"{path}: {g.name}: inconsistent break log ({exc})") from None
            histories.append(history)
            realisations.append(
                {
                    "name": name,
                    "attrs": dict(g.attrs),
                    "beam_cells": beam_cells,
                    "cell_area": cell_area,
                    "break_order": order,
                }
            )
    if not histories:
        raise RunFileError(f"{path}: every realisation diverged; nothing to analyse")
    return RunData(path=str(path), attrs=attrs, params=params, histories=histories, realisations=realisations,
                   excluded=excluded)
