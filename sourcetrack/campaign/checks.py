"""What ``run_study`` checks before anything is written: its arguments, that a rerun does not
silently narrow a stored study, and that the payloads can be shipped to workers."""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

from sourcetrack.config import Scenario
from sourcetrack.errors import InputError, echoed
from sourcetrack.manifest import read_manifest

BACKENDS = ("loky", "dask")


def validate_arguments(
    scenarios: Sequence[Scenario],
    methods: Sequence[str],
    starts: Sequence[int] | None,
    backend: str,
    scheduler: str | None,
    jobs: int | None,
    seed: int,
    known_methods: Iterable[str] | None,
    trial_timeout_s: float | None,
    out_dir: Path,
) -> None:
    if not scenarios:
        raise InputError("no scenario given")
    names: dict[str, int] = {}
    for s in scenarios:
        if s.name in names:
            raise InputError(
                f"two scenarios are named {s.name!r}; variant names would clash", field="name"
            )
        names[s.name] = 1
    methods = list(methods)
    if not methods:
        raise InputError("no method given", field="methods")
    valid = sorted(known_methods) if known_methods is not None else None
    if valid is None:
        from sourcetrack.trackers import available_methods

        valid = available_methods()
    for m in methods:
        if m not in valid:
            raise InputError(
                f"unknown method {echoed(m)}; valid methods: "
                f"{', '.join(valid) or '(none registered)'}",
                field="methods",
            )
    if len(set(methods)) != len(methods):
        raise InputError("a method is listed twice", field="methods")
    if starts is not None:
        if not starts:
            raise InputError("no start given", field="starts")
        if len(set(starts)) != len(starts):
            raise InputError("a start is listed twice", field="starts")
        for s in scenarios:
            for k in starts:
                s.start(k)  # raises InputError when out of range
    if backend not in BACKENDS:
        raise InputError(
            f"unknown backend {backend!r}; valid: {', '.join(BACKENDS)}", field="backend"
        )
    if scheduler and backend != "dask":
        raise InputError("a scheduler needs the dask backend", field="scheduler")
    if jobs is not None and jobs < 1:
        raise InputError(f"must be >= 1, got {jobs}", field="jobs")
    if seed < 0:
        raise InputError(f"must be >= 0, got {seed}", field="seed")
    if trial_timeout_s is not None and not trial_timeout_s > 0:
        raise InputError(f"must be > 0, got {trial_timeout_s}", field="trial_timeout_s")
    if out_dir.exists() and not out_dir.is_dir():
        raise InputError("exists and is not a directory", path=str(out_dir))


def refuse_narrowing(study_json: Path, scenarios: Sequence[Scenario], methods: Sequence[str],
                      starts: Sequence[int] | None) -> None:
    """A run into an existing study must cover what it covered: otherwise trials.csv would be
    silently rewritten for a subset, and the report would take the subset for the study."""
    if not study_json.is_file():
        return
    try:
        before = read_manifest(study_json)
    except InputError:
        return  # not a manifest this run could narrow: it is rewritten
    lost: list[str] = []
    old_methods = set(before.methods)
    if old_methods - set(methods):
        lost.append("methods " + ", ".join(sorted(old_methods - set(methods))))
    old_variants = {v for e in before.scenarios for v in e.variants}
    new_variants = {f"{sc.name}-{k}" for sc in scenarios
                    for k in (starts if starts is not None else range(1, len(sc.starts) + 1))}
    if old_variants - new_variants:
        lost.append("variants " + ", ".join(sorted(old_variants - new_variants)))
    if lost:
        raise InputError(
            f"this study also holds {'; '.join(lost)}: this run would rewrite its trials.csv "
            "for a subset (use another directory, or allow replacing it)",
            path=str(study_json.parent), field="replace")


def refuse_changed_content(study_json: Path, scenarios: Sequence[Scenario],
                           methods: Sequence[str], starts: Sequence[int] | None) -> None:
    """A run into an existing study must run what it ran: a scenario of the same name whose
    settings changed since would rewrite trials.csv (and so the report) for other settings
    under the same variant names. Compared is what a trial depends on (as its record key),
    so a new method installed, or a changed ``study`` section, is not a change."""
    if not study_json.is_file():
        return
    try:
        before = read_manifest(study_json)
    except InputError:
        return
    from sourcetrack.campaign.store import scenario_trial_config
    from sourcetrack.config import VALIDATED_BY_PARENT

    common = [m for m in methods if m in set(before.methods)]
    by_name = {sc.name: sc for sc in scenarios}
    for entry in before.scenarios:
        new = by_name.get(entry.name)
        if new is None or not common:
            continue
        try:
            old = Scenario.model_validate({**entry.resolved, "base_dir": entry.base_dir},
                                          context={VALIDATED_BY_PARENT: True})
        except Exception:  # noqa: BLE001 - settings this version cannot read: changed
            old = None
        ks = [k for k in (starts if starts is not None else range(1, len(new.starts) + 1))
              if f"{new.name}-{k}" in entry.variants]
        for k in ks:
            for m in common:
                was = (scenario_trial_config(old, k, m) if old is not None
                       else {"settings": "unreadable by this version"})
                now = scenario_trial_config(new, k, m)
                if was != now:
                    raise InputError(
                        f"{entry.name}: {_changes(was, now, k)}: this run "
                        "would rewrite its trials.csv for other settings under the same names "
                        "(use another directory, or allow replacing it; the stored trials stay "
                        "on disk)", path=str(study_json.parent), field="replace")


def _flat(data: Any, prefix: str = "") -> dict[str, Any]:
    if not isinstance(data, dict):
        return {prefix: data}
    out: dict[str, Any] = {}
    for key, value in data.items():
        out.update(_flat(value, f"{prefix}.{key}" if prefix else str(key)))
    return out


def _changes(was: dict[str, Any], now: dict[str, Any], start: int) -> str:
    """``sonde.threshold is 0.2 here but 0.1 in the stored study``, for the first few."""
    a, b = _flat(was), _flat(now)
    keys = sorted(k for k in a.keys() | b.keys() if a.get(k) != b.get(k))
    said = []
    for key in keys[:3]:
        name = f"starts.{start - 1}" if key == "start_xy" else key
        said.append(f"{name} is {echoed(b.get(key), 40)} here but {echoed(a.get(key), 40)} "
                    "in the stored study")
    more = f" (and {len(keys) - 3} more)" if len(keys) > 3 else ""
    return "; ".join(said) + more


def check_picklable(objs: dict[str, Any]) -> None:
    """Fail before dispatch, not with a hung worker, if a payload cannot be shipped."""
    import cloudpickle

    for what, obj in objs.items():
        try:
            cloudpickle.dumps(obj)
        except Exception as exc:
            raise InputError(
                f"{what} cannot be sent to worker processes ({type(exc).__name__}: {exc})"
            ) from None
