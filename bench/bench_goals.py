"""The speed figures of issue 18, each printed beside its goal (part of `make bench`).

    OMP_NUM_THREADS=1 NUMBA_NUM_THREADS=1 .venv/bin/python bench/bench_goals.py [--parts ...]

Parts (all by default; each prints `figure | measured | goal | met | load`):
- ``methods``: every method's real-time factor, simulated search seconds over the wall time of
  ``run_trial`` *set-up included*, one core, after one warm-up trial per method (numba's cache
  loaded): the median over the trials that ran the full 600 s (failures) and the sum over all
  (a, b, c × both starts × seeds 0, 1). Goal ≥ 10,000× (proposed, cimb, bessel), ≥ 1,000× (the
  methods library).
- ``fixed``: a trial's fixed cost, ``run_trial`` with ``tracker.max_time`` = one sonde interval
  (one update), median of 15, without and with its log. Goal ≤ 5 ms.
- ``log``: what a trial's log costs, per method: the same trials (a, b, c × both starts ×
  seeds 0, 1) run with and without a log, alternating trial by trial; printed per update
  beyond the file (the estimate and the record) and per file (``TrialLogRecorder.write``,
  timed around the call). The issue measured 3.5–4.8 ms per file + 14 µs per update; reported.
- ``bessel``: Bessel's decision (``next_waypoint``) after 40 updates with hits against a fresh
  decision (uniform prior), median of 200 calls each, on the model-consistent plume of
  ``bench_bessel.py``. Goal ≤ 1.2×.
- ``study``: the paper's study (``compare scenarios/{a,b,c}.yaml``, plumes cached) in fresh
  directories with ``--jobs 1`` and ``--jobs 2``, alternating, whole-process wall time; the
  ratio (goal ≤ 0.6×), the study's rate (Σ simulated s / wall; goal ≥ 15,000×), the parallel
  efficiency (Σ trial wall / (2 × wall)) and the study's rate against the slowest method's own
  rate (Σ runtime / Σ trial wall of that method in the ``--jobs 1`` run; goal ≥ 1.6×). The
  two ratios are the medians of the pairs' own ratios (a drifting host moves both runs of a
  pair alike).
- ``study-large``: the same with 40 trials in every cell (``--min-trials 40 --max-trials
  40``: 720 trials), where the study's start (≈ 1.3 s of the workers' own CPU) no longer
  weighs; not in the default parts (about 4 minutes at ``--reps 3``).
- ``cores``: this machine's ceiling for the study goals: one fixed batch of trials (no study
  machinery) in one process alone, then in two processes at once; 2 × alone / together is the
  most two workers can give on these cores (1.0× per process on two real cores).
- ``dask``: the same study with ``--backend dask --jobs 2`` (a LocalCluster of 2 workers).

Timings on a shared machine carry other processes' load (printed beside each figure): compare
pairs, and repeat on a quiet machine for absolute figures. Nothing here is a test.
"""

from __future__ import annotations

import argparse
import csv
import math
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MAIN = ["proposed", "cimb", "bessel"]
LARGE_CELL_TRIALS = 40  # study-large: trials in every cell
LIBRARY = ["proposed_predictive", "surge_cast", "spiral", "surge_spiral",
           "space_aware_infotaxis", "entrotaxis", "particle_filter"]


def load() -> str:
    return f"{os.getloadavg()[0]:.1f}"


def say(figure: str, measured: str, goal: str, met: bool | None) -> None:
    mark = "—" if met is None else ("yes" if met else "NO")
    print(f"{figure} | {measured} | {goal} | {mark} | load {load()}", flush=True)


def _scenarios(plumes: Path, overrides: dict | None = None):
    from sourcetrack.config import load_scenario, with_overrides
    from sourcetrack.sim.store import ensure_plume, load_plume

    out = []
    for name in "abc":
        sc = load_scenario(ROOT / "scenarios" / f"{name}.yaml")
        if overrides:
            sc = with_overrides(sc, overrides, path=name)
        out.append((sc, load_plume(Path(ensure_plume(sc, plumes)))))
    return out


def part_methods(plumes: Path, seeds: int, methods: list[str]) -> None:
    from sourcetrack.trial import run_trial

    scen = _scenarios(plumes)
    for method in methods:
        for sc, field in scen:  # warm-up: every kernel loaded (or compiled) before timing;
            for start in (1, 2):  # the edge band's, for one, only on some scenarios' paths
                run_trial(sc, start, method, 99, field)
        full, sim_s, wall_s, cpu_s = [], 0.0, 0.0, 0.0
        for sc, field in scen:
            for start in (1, 2):
                for seed in range(seeds):
                    t0, c0 = time.perf_counter(), time.process_time()
                    r = run_trial(sc, start, method, seed, field)
                    w = time.perf_counter() - t0
                    cpu_s += time.process_time() - c0
                    sim_s += r.runtime_s
                    wall_s += w
                    if not r.success:
                        full.append(r.runtime_s / w)
        goal = 10_000 if method in MAIN else 1_000
        med = statistics.median(full) if full else math.nan
        say(f"{method}: 600 s trial, real-time factor (median of {len(full)} full trials)",
            f"{med:,.0f}×" if full else "no full-length trial", f"≥ {goal:,}×",
            (med >= goal) if full else None)
        say(f"{method}: all {seeds * 6} trials, Σ simulated s / Σ wall (/ Σ CPU s)",
            f"{sim_s / wall_s:,.0f}× ({sim_s / cpu_s:,.0f}× by CPU time)", f"≥ {goal:,}×",
            sim_s / wall_s >= goal)


def part_fixed(plumes: Path) -> None:
    from sourcetrack.trial import run_trial

    (sc, field), *_ = _scenarios(plumes, {"tracker.max_time": 1.0})
    tmp = Path(tempfile.mkdtemp(prefix="bench-goals-"))
    try:
        for method in MAIN:
            for log in (False, True):
                times, cpu = [], []
                for i in range(16):
                    path = tmp / f"{i}.h5" if log else None
                    t0, c0 = time.perf_counter(), time.process_time()
                    run_trial(sc, 1, method, i, field, log_path=path)
                    times.append(time.perf_counter() - t0)
                    cpu.append(time.process_time() - c0)
                ms = 1e3 * statistics.median(times[1:])
                cpu_ms = 1e3 * statistics.median(cpu[1:])
                say(f"{method}: fixed cost of a trial (one update){' + its log' if log else ''}",
                    f"{ms:.2f} ms ({cpu_ms:.2f} ms CPU)", "≤ 5 ms", ms <= 5.0)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def part_log(plumes: Path) -> None:
    import sourcetrack.triallog as triallog
    from sourcetrack.trial import run_trial

    scenarios = _scenarios(plumes)
    tmp = Path(tempfile.mkdtemp(prefix="bench-goals-"))
    write = triallog.TrialLogRecorder.write
    spent = [0.0]

    def timed_write(self, *args, **kwargs):
        t0 = time.perf_counter()
        try:
            return write(self, *args, **kwargs)
        finally:
            spent[0] += time.perf_counter() - t0

    triallog.TrialLogRecorder.write = timed_write
    try:
        for method in MAIN:
            run_trial(scenarios[0][0], 1, method, 99, scenarios[0][1], log_path=tmp / "w.h5")
            wall = {False: 0.0, True: 0.0}
            updates = files = 0
            spent[0] = 0.0
            for sc, field in scenarios:
                for start in (1, 2):
                    for seed in (0, 1):
                        for log in ((False, True) if seed % 2 else (True, False)):
                            t0 = time.perf_counter()
                            r = run_trial(sc, start, method, seed, field,
                                          log_path=tmp / "x.h5" if log else None)
                            wall[log] += time.perf_counter() - t0
                        updates += r.updates
                        files += 1
            per_update = (wall[True] - spent[0] - wall[False]) / updates
            say(f"{method}: a trial's log, per update beyond the file / per file",
                f"{per_update * 1e6:.1f} µs / {spent[0] / files * 1e3:.2f} ms "
                f"({updates} updates, {files} trials)", "reported", None)
    finally:
        triallog.TrialLogRecorder.write = write
        shutil.rmtree(tmp, ignore_errors=True)


def part_bessel() -> None:
    import numpy as np

    from sourcetrack.grid import Grid
    from sourcetrack.trackers import bessel as B
    from sourcetrack.trackers.base import TrackerContext

    grid = Grid(100, 50, 5.0)
    ctx = TrackerContext(grid=grid, flow_velocity=(1.2247, 1.2247), start_xy=(60.0, 60.0),
                         threshold=0.1, sonde_interval_s=1.0)
    tr = B.BesselTracker(ctx, B.BesselParams(diffusivity=0.5))
    t = tr.tables
    hit_map = t.source_map(t.p_hit, *grid.cell_of(2.5, 2.5)) >= 0.5

    def decision_ms() -> float:
        tr.next_waypoint()
        times = []
        for _ in range(200):
            t0 = time.perf_counter()
            tr.next_waypoint()
            times.append(time.perf_counter() - t0)
        return 1e3 * statistics.median(times)

    fresh = decision_ms()
    xy = np.array((60.0, 60.0))
    hits = 0
    while tr.n_updates < 40:
        conc = 1.0 if hit_map[grid.cell_of(*xy)] else 0.0
        hits += conc >= 0.1
        tr.update((float(xy[0]), float(xy[1])), conc)
        wp = np.array(tr.next_waypoint())
        step = wp - xy
        dist = math.hypot(*step)
        xy = wp if dist <= 2.0 else xy + step / dist * 2.0
    after = decision_ms()
    say(f"bessel: decision after 40 updates ({hits} hits) / fresh decision",
        f"{after:.3f} / {fresh:.3f} ms = {after / fresh:.2f}×", "≤ 1.2×", after / fresh <= 1.2)


def _study(out: Path, plumes: Path, extra: list[str]) -> tuple[float, list[dict]]:
    shutil.rmtree(out, ignore_errors=True)
    cmd = [sys.executable, "-m", "sourcetrack.cli", "compare",
           *(str(ROOT / "scenarios" / f"{n}.yaml") for n in "abc"),
           "--out", str(out), "--plumes", str(plumes), *extra]
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, cwd=tempfile.gettempdir(), stdout=subprocess.DEVNULL,
                   env={**os.environ, "PYTHONPATH": str(ROOT)})
    wall = time.perf_counter() - t0
    with open(out / "trials.csv", newline="") as fh:
        return wall, list(csv.DictReader(fh))


def _rate(rows: list[dict], wall: float) -> float:
    return sum(float(r["runtime_s"]) for r in rows) / wall


def _codec(plumes: Path) -> str:
    """How the plume files of scenario a are compressed: files written before the Blosc
    codec stay gzip (the content key does not name the codec), and decode 3-4x slower."""
    import h5py

    try:
        with h5py.File(plumes / "a.h5", "r") as h5:
            return str(h5.attrs.get("compression", h5["concentration"].compression))
    except OSError:
        return "no a.h5 yet (the study writes it)"


def part_study(plumes: Path, reps: int, cell_trials: int | None = None) -> None:
    """The paper's study, or (``cell_trials``) the same with that many trials in every cell."""
    what = "paper's study" if cell_trials is None else f"study of {cell_trials} trials a cell"
    extra = [] if cell_trials is None else ["--min-trials", str(cell_trials),
                                            "--max-trials", str(cell_trials)]
    say(f"{what}: the plume files' codec (a fresh clone writes Blosc-LZ4)",
        _codec(plumes), "reported", None)
    tmp = Path(tempfile.mkdtemp(prefix="bench-goals-"))
    try:
        # Untimed: a compile of the kernels (first run of a source version) or a cold page
        # cache would otherwise land in the first pair's --jobs 1 run.
        _study(tmp / "warm", plumes, ["--jobs", "1", "--min-trials", "1", "--max-trials", "1"])
        one, two = [], []
        for _ in range(reps):
            one.append(_study(tmp / "j1", plumes, ["--jobs", "1", *extra]))
            two.append(_study(tmp / "j2", plumes, ["--jobs", "2", *extra]))
        # Each figure is taken per rep from the pair run one after the other, then the median:
        # the host's speed drifts (by 25 % within half an hour here), and a ratio of two
        # medians from different minutes would carry that drift.
        w1 = statistics.median(w for w, _ in one)
        w2 = statistics.median(w for w, _ in two)
        ratios = [b[0] / a[0] for a, b in zip(one, two, strict=True)]
        ratio = statistics.median(ratios)
        say(f"{what}, --jobs 2 / --jobs 1 (whole command, median of {reps} pairs)",
            f"{ratio:.2f}× (pairs {min(ratios):.2f}–{max(ratios):.2f}; medians {w2:.2f} / "
            f"{w1:.2f} s)", "≤ 0.6×", ratio <= 0.6)
        rate2 = statistics.median(_rate(r, w) for w, r in two)
        say(f"{what}, --jobs 2: Σ simulated s / wall", f"{rate2:,.0f}×", "≥ 15,000×",
            rate2 >= 15_000)
        eff = statistics.median(sum(float(x["wall_s"]) for x in r) / (2 * w) for w, r in two)
        say(f"{what}, --jobs 2: parallel efficiency Σ trial wall / (2 × wall)",
            f"{100 * eff:.1f} %", "≥ 80 %", eff >= 0.8)
        against = []  # per pair: the --jobs 2 rate over the slowest method's own (--jobs 1)
        for (_, rows1), (wall2, rows2) in zip(one, two, strict=True):
            own = {}
            for m in sorted({r["method"] for r in rows1}):
                mine = [r for r in rows1 if r["method"] == m]
                own[m] = (sum(float(r["runtime_s"]) for r in mine)
                          / sum(float(r["wall_s"]) for r in mine))
            slowest = min(own, key=own.get)
            against.append((_rate(rows2, wall2) / own[slowest], slowest, own[slowest]))
        mid = statistics.median(a for a, _, _ in against)
        names = sorted({m for _, m, _ in against})
        say(f"{what}, --jobs 2 rate / slowest method's own rate ({', '.join(names)}: "
            f"{min(r for *_, r in against):,.0f}–{max(r for *_, r in against):,.0f}×)",
            f"{mid:.2f}× (pairs {min(a for a, *_ in against):.2f}–"
            f"{max(a for a, *_ in against):.2f})", "≥ 1.6×", mid >= 1.6)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def _batch_worker(plumes: str, barrier, out) -> None:
    """One process: warm up, wait for the others, then time the same batch of trials."""
    from sourcetrack.trial import run_trial

    scen = _scenarios(Path(plumes))
    batch = [(sc, field, start, method) for sc, field in scen for start in (1, 2)
             for method in MAIN]
    for method in MAIN:
        run_trial(scen[0][0], 1, method, 99, scen[0][1])  # numba's cache loaded
    barrier.wait()
    t0, c0 = time.perf_counter(), time.process_time()
    for sc, field, start, method in batch:
        run_trial(sc, start, method, 0, field)
    out.put((time.perf_counter() - t0, time.process_time() - c0))


def _batch(plumes: Path, n: int) -> list[tuple[float, float]]:
    import multiprocessing as mp

    ctx = mp.get_context("spawn")
    barrier, out = ctx.Barrier(n), ctx.Queue()
    procs = [ctx.Process(target=_batch_worker, args=(str(plumes), barrier, out))
             for _ in range(n)]
    for p in procs:
        p.start()
    got = [out.get() for _ in procs]
    for p in procs:
        p.join()
    return got


def part_cores(plumes: Path, reps: int) -> None:
    """The machine's own ceiling for the study goals: the same batch of trials (a, b, c × both
    starts × proposed, cimb, bessel, seed 0, no log, no study machinery) in one process alone,
    then in two processes at once. Two independent processes reach (2 × alone / together) ×
    the throughput of one; no scheduling of a study can do better."""
    alone, together = [], []
    for _ in range(reps):
        alone.append(_batch(plumes, 1)[0][0])
        together.append(statistics.mean(w for w, _ in _batch(plumes, 2)))
    a, t = statistics.median(alone), statistics.median(together)
    say(f"machine: the same trials in 2 processes at once / 1 alone (wall per process, median "
        f"of {reps})", f"{t:.2f} / {a:.2f} s = {t / a:.2f}×", "1.00× (2 real cores)", None)
    say("machine: 2 processes' throughput / 1 process's (the ceiling of --jobs 2)",
        f"{2 * a / t:.2f}× (best --jobs 2 / --jobs 1: {t / (2 * a):.2f}×; efficiency "
        f"{100 * a / t:.0f} %)", "≥ 1.6× to allow the study goals", 2 * a / t >= 1.6)


def part_dask(plumes: Path) -> None:
    try:
        import distributed  # noqa: F401
    except ImportError:
        say("paper's study, --backend dask --jobs 2", "dask not installed", "reported", None)
        return
    tmp = Path(tempfile.mkdtemp(prefix="bench-goals-"))
    try:
        wall, rows = _study(tmp / "dask", plumes, ["--backend", "dask", "--jobs", "2"])
        say("paper's study, --backend dask --jobs 2 (LocalCluster): Σ simulated s / wall",
            f"{_rate(rows, wall):,.0f}× ({wall:.2f} s)", "reported", None)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--parts", nargs="+",
                    default=["methods", "fixed", "log", "bessel", "cores", "study", "dask"],
                    choices=["methods", "fixed", "log", "bessel", "cores", "study",
                             "study-large", "dask"])
    ap.add_argument("--plumes", type=Path, default=ROOT / "results" / "plumes")
    ap.add_argument("--seeds", type=int, default=2, help="seeds per variant (methods)")
    ap.add_argument("--reps", type=int, default=3, help="study runs per --jobs value")
    ap.add_argument("--methods", default=",".join(MAIN + LIBRARY),
                    help="comma-separated methods (methods part)")
    args = ap.parse_args()
    print("figure | measured | goal | met | load (1 min)", flush=True)
    for part in args.parts:
        if part == "methods":
            part_methods(args.plumes, args.seeds, args.methods.split(","))
        elif part == "fixed":
            part_fixed(args.plumes)
        elif part == "log":
            part_log(args.plumes)
        elif part == "bessel":
            part_bessel()
        elif part == "cores":
            part_cores(args.plumes, args.reps)
        elif part == "study":
            part_study(args.plumes, args.reps)
        elif part == "study-large":
            part_study(args.plumes, args.reps, cell_trials=LARGE_CELL_TRIALS)
        else:
            part_dask(args.plumes)
    return 0


if __name__ == "__main__":
    sys.exit(main())
