"""The exploration table (docs/exploration.md): per variant, method and explore mode, how often
and how soon the boat found the plume, how often it localised the source, and at what cost.

The explore mode of a trial is read from its study's resolved scenario (``search.explore`` and
``search.reacquire_after`` in study.json), never from a study's label, so a report of several
studies (the main one and its ``--alternative`` studies) groups the cells by what actually ran.
The measures are the stored trial outcome (``sourcetrack.outcome``: ``first_hit_s``,
``path_m``, ``success``, ``localised``, ``runtime_s``), read once by ``build.load_trials``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
import pandas as pd

from sourcetrack.report.sensitivity.study import Study
from sourcetrack.report.stats import method_label, natural_key, order_methods, wilson_interval

NONE = "none"  # the paper's search: the tracker steers from t = 0
UNKNOWN = "not recorded"  # no study.json, or a scenario it does not resolve
MISSING = "–"
FILE_NAME = "exploration.csv"


def explore_label(search: Any) -> str:
    """``cast``, ``none + reacquire after 60 s``, ...: a resolved ``search`` section in words.
    A scenario resolved before the section existed ran the paper's search: ``none``."""
    if search is None:
        return NONE
    if not isinstance(search, dict):
        return UNKNOWN
    mode = str(search.get("explore") or NONE)
    after = search.get("reacquire_after")
    if isinstance(after, int | float) and not isinstance(after, bool):
        return f"{mode} + reacquire after {after:g} s"
    return mode


def explore_of_scenarios(config: dict[str, Any] | None) -> dict[str, str]:
    """Scenario name -> explore label, from study.json's resolved scenarios."""
    out: dict[str, str] = {}
    for entry in (config or {}).get("scenarios") or []:
        if isinstance(entry, dict) and isinstance(entry.get("resolved"), dict):
            out[str(entry.get("name"))] = explore_label(entry["resolved"].get("search"))
    return out


def explore_of_variants(study: Study) -> dict[str, str]:
    """Variant -> explore label of the scenario it belongs to."""
    by_scenario = explore_of_scenarios(study.config)
    return {v: by_scenario.get(study.scenario_of_variant[v], UNKNOWN) for v in study.variants}


def explores(studies: Sequence[Study]) -> bool:
    """True when any study ran a search other than the paper's: the table is then shown."""
    return any(mode not in (NONE, UNKNOWN)
               for s in studies for mode in explore_of_variants(s).values())


@dataclass(frozen=True)
class ExploreCell:
    """One (study, variant, method) cell. ``first_hits``/``median_first_hit_s`` and
    ``median_path_m`` are None when the trials do not record the search effort (a study made
    before ``first_hit_s``/``path_m`` existed); ``localised`` when they do not record it."""

    study: str
    variant: str
    method: str
    explore: str
    trials: int
    first_hits: int | None
    median_first_hit_s: float  # over the trials with a hit; NaN: none had one
    successes: int
    localised: int | None
    median_localise_s: float  # runtime of the localised trials; NaN: none localised
    median_path_m: float | None

    @property
    def false_convergences(self) -> int | None:
        return None if self.localised is None else self.successes - self.localised


def _median(values: np.ndarray) -> float:
    values = values[np.isfinite(values)]
    return float(np.median(values)) if values.size else math.nan


def cell_of(study: str, variant: str, method: str, explore: str, t: pd.DataFrame
            ) -> ExploreCell:
    """The cell's counts and medians from its outcome rows (crashed trials already removed)."""
    success = t["success"].to_numpy(bool)
    loc = t["localised"].to_numpy(float)
    path = t["path_m"].to_numpy(float) if "path_m" in t.columns else np.full(len(t), np.nan)
    first = (t["first_hit_s"].to_numpy(float) if "first_hit_s" in t.columns
             else np.full(len(t), np.nan))
    recorded = bool(len(t)) and bool(np.isfinite(path).all())  # first_hit_s empty = no hit
    localised = None if np.isnan(loc).any() else loc == 1.0
    return ExploreCell(
        study, variant, method, explore, len(t),
        int(np.isfinite(first).sum()) if recorded else None,
        _median(first) if recorded else math.nan,
        int(success.sum()),
        None if localised is None else int(localised.sum()),
        math.nan if localised is None else _median(t["runtime_s"].to_numpy(float)[localised]),
        _median(path) if recorded else None,
    )


def _explore_key(label: str) -> tuple:
    """``none`` first, then the modes by name, each before its re-acquisition variants."""
    base, _, rest = label.partition(" + ")
    return (base != NONE, label == UNKNOWN, natural_key(base), rest != "", natural_key(rest))


def explore_cells(studies: Sequence[Study]) -> list[ExploreCell]:
    """Every (study, variant, method) cell, ordered by variant, method, explore mode, study."""
    cells = []
    for study in studies:
        mode = explore_of_variants(study)
        for (variant, method), t in study.trials.groupby(["variant", "method"], sort=False):
            cells.append(cell_of(study.label, str(variant), str(method), mode[str(variant)], t))
    methods = {m: k for k, m in enumerate(order_methods(c.method for c in cells))}
    order = {s.label: k for k, s in enumerate(studies)}
    cells.sort(key=lambda c: (natural_key(c.variant), methods[c.method], _explore_key(c.explore),
                              order[c.study]))
    return cells


def _num(x: float | None) -> str:
    return MISSING if x is None or math.isnan(x) else f"{x:.0f}"


def _of(k: int | None, n: int) -> str:
    return "n/a" if k is None else f"{k}/{n}"


def localised_text(k: int | None, n: int) -> str:
    """``k/n (p %) [Wilson 95 % interval]``."""
    if k is None:
        return "n/a"
    lo, hi = wilson_interval(k, n)
    return f"{k}/{n} ({100 * k / n:.0f} %) [{100 * lo:.0f}–{100 * hi:.0f}]"


def _repeated(cells: Sequence[ExploreCell]) -> bool:
    return len({(c.variant, c.method, c.explore) for c in cells}) < len(cells)


def explore_rows(cells: Sequence[ExploreCell]) -> tuple[list[str], list[list[str]]]:
    """The long table: one row a cell (with a ``study`` column when one variant, method and
    explore mode come from several studies)."""
    several = _repeated(cells)
    header = ["variant", "method", "explore", *(["study"] if several else []), "n",
              "first hit", "median t first hit (s)", "success", "localised [95 %]",
              "false conv.", "median t localise (s)", "median path (m)"]
    rows = []
    for c in cells:
        rows.append([c.variant, method_label(c.method), c.explore,
                     *([c.study] if several else []), str(c.trials), _of(c.first_hits, c.trials),
                     _num(c.median_first_hit_s), f"{c.successes}/{c.trials}",
                     localised_text(c.localised, c.trials),
                     "n/a" if c.false_convergences is None else str(c.false_convergences),
                     _num(c.median_localise_s), _num(c.median_path_m)])
    return header, rows


def matrix_rows(cells: Sequence[ExploreCell]) -> tuple[list[str], list[list[str]]]:
    """The compact table: per variant, ``localised (first hits)`` for every method x explore
    mode (x study, when one mode comes from several studies)."""
    several = _repeated(cells)
    columns: list[tuple[str, str, str]] = []
    by: dict[tuple[str, str, str, str], ExploreCell] = {}
    methods = {m: k for k, m in enumerate(order_methods(c.method for c in cells))}
    for c in sorted(cells, key=lambda c: (methods[c.method], _explore_key(c.explore))):
        col = (c.method, c.explore, c.study if several else "")
        if col not in columns:
            columns.append(col)
        by[(c.variant, *col)] = c
    variants = sorted({c.variant for c in cells}, key=natural_key)
    header = ["variant", *(" ".join(x for x in (method_label(m), e, s) if x)
                           for m, e, s in columns)]
    rows = []
    for v in variants:
        row = [v]
        for col in columns:
            c = by.get((v, *col))
            row.append(MISSING if c is None else
                       f"{'n/a' if c.localised is None else c.localised} "
                       f"({'n/a' if c.first_hits is None else c.first_hits})")
        rows.append(row)
    return header, rows


def pooled_rows(cells: Sequence[ExploreCell]) -> tuple[list[str], list[list[str]]]:
    """Per method and explore mode (x study, when a mode repeats), summed over the variants:
    localised / trials with its Wilson interval, first hits, false convergences."""
    several = _repeated(cells)
    methods = {m: k for k, m in enumerate(order_methods(c.method for c in cells))}
    groups: dict[tuple[str, str, str], list[ExploreCell]] = {}
    for c in sorted(cells, key=lambda c: (methods[c.method], _explore_key(c.explore))):
        groups.setdefault((c.method, c.explore, c.study if several else ""), []).append(c)
    header = ["method", "explore", *(["study"] if several else []), "variants", "localised [95 %]",
              "first hit", "false conv."]
    rows = []
    for (method, explore, label), group in groups.items():
        n = sum(c.trials for c in group)
        loc = None if any(c.localised is None for c in group) else sum(
            c.localised or 0 for c in group)
        hits = None if any(c.first_hits is None for c in group) else sum(
            c.first_hits or 0 for c in group)
        false = None if loc is None else sum(c.successes for c in group) - loc
        rows.append([method_label(method), explore, *([label] if several else []),
                     str(len(group)), localised_text(loc, n), _of(hits, n),
                     "n/a" if false is None else str(false)])
    return header, rows


def explore_frame(cells: Sequence[ExploreCell]) -> pd.DataFrame:
    """``exploration.csv``: the cells at full precision (empty: not recorded)."""
    return pd.DataFrame([asdict(c) | {"false_convergences": c.false_convergences}
                         for c in cells])


CAPTION = ("Finding the plume, per variant, method and explore mode (the study's resolved "
           "search.explore, + its reacquire_after when set): n trials; first hit = trials with "
           "an above-threshold probe, and the median time to it over those; success by the "
           "paper's rule; localised (a success within scoring.localised_radius) with its Wilson "
           "95 % interval; false conv. = successes not localised; median time to localise over "
           "the localised trials (their runtime); median path length over all trials")
POOLED_CAPTION = ("Summed over the variants, per method and explore mode: localised / trials "
                  "[Wilson 95 % interval], trials with a first hit, false convergences")
MATRIX_CAPTION = ("localised trials (trials with a first hit) per variant and explore "
                  "mode; n per cell in the table below")
