"""Where finished trials live: one JSON record per trial, keyed by content, written atomically.

Layout under the study directory ``DIR``::

    DIR/trials/<key>.json   one record per finished trial (the source of truth)
    DIR/trials/<key>.h5     that trial's log, when the trial function wrote one
    DIR/trials.csv          regenerated (atomically) from the records the rule keeps
    DIR/study.json          configuration, versions, seed, summary

A trial's key hashes everything that determines its outcome: the resolved scenario without
its ``study`` section (sampling parameters do not change a trial) and with only the chosen
start, the method, the trial index, the seed and the trial function's name. A changed
configuration therefore gets new keys, hence new trials, and never mixes with old records,
which stay on disk untouched. A record is written only after its log, so a record's
presence means the trial is complete; a kill at any moment leaves at most an orphan
temporary file (ignored) or a log without a record (overwritten when the trial is rerun).
Records and logs are renamed into place but not fsynced: after a crash of the machine (not
of the process) one may be empty, which ``get`` reads as missing, so the trial is rerun.
"""

from __future__ import annotations

import contextlib
import csv
import datetime as _dt
import io
import json
import math
import os
import warnings
from collections.abc import Iterable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from sourcetrack.atomic import atomic_path, write_text_atomic
from sourcetrack.config import Scenario
from sourcetrack.hashing import content_hash
from sourcetrack.outcome import MEASUREMENT_FIELDS, TRIALS_CSV_COLUMNS

if TYPE_CHECKING:
    from sourcetrack.campaign.runner import TrialSpec

RECORD_SCHEMA = 3  # 3: trials record path_m and first_hit_s

#: ``trials.csv`` (defined with the outcome it carries)
CSV_COLUMNS = TRIALS_CSV_COLUMNS

def scenario_trial_config(scenario: Scenario, start: int, method: str) -> dict[str, Any]:
    """The part of a scenario's resolved configuration that a trial of ``method`` from
    ``start`` depends on: everything but the ``study`` section, the other starts and the other
    methods' parameter sections (so installing a new method leaves stored trials valid)."""
    data = scenario.resolved()
    data.pop("study", None)
    if not scenario.search.active:  # the paper's search: keys of trials stored before it stay
        data.pop("search", None)
    data.pop("base_dir", None)
    starts = data.pop("starts")
    data["start_xy"] = list(starts[start - 1])
    shared = type(scenario.tracker).model_fields
    data["tracker"] = {k: v for k, v in data["tracker"].items() if k in shared or k == method}
    return data


def trial_key(
    config: dict[str, Any], *, start: int, method: str, trial: int, seed: int, trial_fn: str
) -> str:
    """Content key of one trial (20 hex digits of SHA-256)."""
    return content_hash(
        {
            "schema": RECORD_SCHEMA,
            "config": config,
            "start": start,
            "method": method,
            "trial": trial,
            "seed": seed,
            "trial_fn": trial_fn,
        },
        digits=20,
    )


class TrialStore:
    """Per-trial records under ``DIR/trials``; reading never creates anything."""

    def __init__(self, out_dir: Path):
        self.out_dir = Path(out_dir)
        self.trials_dir = self.out_dir / "trials"

    def record_path(self, key: str) -> Path:
        return self.trials_dir / f"{key}.json"

    def log_path(self, key: str) -> Path:
        return self.trials_dir / f"{key}.h5"

    def get(self, key: str) -> dict[str, Any] | None:
        """The stored record for ``key``, or None (missing or unreadable: rerun the trial)."""
        path = self.record_path(key)
        try:
            text = path.read_text(encoding="utf-8")
        except FileNotFoundError:
            return None
        try:
            record = json.loads(text)
        except json.JSONDecodeError:
            warnings.warn(f"{path}: unreadable trial record, the trial will be rerun", stacklevel=2)
            return None
        if not isinstance(record, dict) or record.get("key") != key:
            warnings.warn(f"{path}: record does not match its key, rerunning", stacklevel=2)
            return None
        return record

    def put(self, record: dict[str, Any], log_bytes: bytes | None = None) -> dict[str, Any]:
        """Store a finished trial: its log first (if shipped back as bytes), then the record.

        Returns the record as stored (with its ``log`` name filled in).
        """
        key = record["key"]
        if log_bytes is not None:
            with atomic_path(self.log_path(key)) as tmp:
                tmp.write_bytes(log_bytes)
            record = {**record, "log": self.log_path(key).name}
        # Not fsynced (as the logs are not): a record emptied by a crash of the machine reads
        # as unreadable in ``get``, and its trial is rerun.
        write_text_atomic(self.record_path(key), json.dumps(record, indent=1, sort_keys=True),
                          durable=False)
        return record


def outcome_of(record: dict[str, Any]) -> bool | None:
    """The sampling rule's view of a record: True/False, or None for an errored trial."""
    if record.get("status") != "ok":
        return None
    return bool(record.get("success"))


def _cell_text(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "True" if value else "False"
    if isinstance(value, float):
        return "nan" if math.isnan(value) else repr(value)
    return str(value)


def row_values(record: dict[str, Any]) -> dict[str, Any]:
    """The ``trials.csv`` columns of a record, as values (None: empty)."""
    row = {c: record.get(c) for c in CSV_COLUMNS}
    if record.get("status") != "ok":
        # An errored trial is neither a success nor a failure.
        for name, _ in MEASUREMENT_FIELDS:
            if name != "wall_s":
                row[name] = None
    return row


def csv_row(record: dict[str, Any]) -> list[str]:
    row = row_values(record)
    return [_cell_text(row[c]) for c in CSV_COLUMNS]


def row_sort_key(record: dict[str, Any]) -> tuple[str, int, str, int]:
    return (
        str(record["scenario"]),
        int(record["start"]),
        str(record["method"]),
        int(record["trial"]),
    )


def write_trials_csv(path: Path, records: Iterable[dict[str, Any]], parquet: bool = True,
                     durable: bool = True) -> None:
    """Write ``trials.csv`` atomically, rows sorted by (scenario, start, method, trial), and
    (``parquet``) the same table as ``trials.parquet`` beside it when pyarrow is installed.
    A study refreshes trials.csv while it runs without the parquet file (about 40 ms a
    write, taken from the workers), which it writes when the run stops; the refreshes are
    not fsynced (``durable=False``: the records are the truth, and a rerun writes the table
    again), the table of a finished run is."""
    rows = sorted(records, key=row_sort_key)
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(CSV_COLUMNS)
    for record in rows:
        writer.writerow(csv_row(record))
    write_text_atomic(path, buf.getvalue(), durable)  # the main file first: parquet is optional
    if parquet:
        write_trials_parquet(Path(path).with_suffix(".parquet"), rows)


#: The type of each ``trials.csv`` column in ``trials.parquet`` (the others are strings).
PARQUET_TYPES: dict[str, type] = {"start": int, "trial": int, "seed": int,
                                  **dict(MEASUREMENT_FIELDS)}


def import_parquet_writer() -> None:
    """Import pyarrow's parquet writer now, if installed (0.13 s): a study does it while its
    workers check the plumes, instead of after its last trial, when nothing else runs."""
    with contextlib.suppress(Exception):  # only a warm-up: the real write says what failed
        import pyarrow  # noqa: F401
        import pyarrow.parquet  # noqa: F401


def arrow_array(pa: Any, values: list[Any], typ: type) -> Any:
    """A pyarrow array of ``values`` (``typ`` bool, int, float or str; None: null) built from
    its buffers. Equal to ``pa.array(values, type=...)``, which imports pandas on its first
    call (0.3 s, before a study's first trial or after its last) to test for pandas objects."""
    n = len(values)
    valid = np.fromiter((v is not None for v in values), dtype=bool, count=n)
    nulls = n - int(valid.sum())
    bitmap = pa.py_buffer(np.packbits(valid, bitorder="little")) if nulls else None
    if typ is str:
        data = [b"" if v is None else str(v).encode() for v in values]
        offsets = np.zeros(n + 1, dtype=np.int32)
        np.cumsum([len(b) for b in data], out=offsets[1:])
        return pa.Array.from_buffers(pa.string(), n, [bitmap, pa.py_buffer(offsets),
                                                       pa.py_buffer(b"".join(data))], nulls)
    if typ is bool:
        bits = np.fromiter((bool(v) for v in values), dtype=bool, count=n)
        return pa.Array.from_buffers(pa.bool_(), n, [
            bitmap, pa.py_buffer(np.packbits(bits, bitorder="little"))], nulls)
    dtype, arrow_type = (np.int64, pa.int64()) if typ is int else (np.float64, pa.float64())
    numbers = np.fromiter((0 if v is None else typ(v) for v in values), dtype=dtype, count=n)
    return pa.Array.from_buffers(arrow_type, n, [bitmap, pa.py_buffer(numbers)], nulls)


def write_trials_parquet(path: Path, records: list[dict[str, Any]]) -> bool:
    """``trials.parquet``: the columns of trials.csv, in its order and row order, typed (bool,
    int64, float64, string; an empty CSV cell is a null, a NaN stays NaN). Written atomically;
    without pyarrow nothing is written and a stale file from an earlier run is removed (it
    would disagree with the new trials.csv). Returns whether it was written."""
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        Path(path).unlink(missing_ok=True)
        return False
    values = [row_values(r) for r in records]
    table = pa.Table.from_arrays(
        [arrow_array(pa, [v[c] for v in values], PARQUET_TYPES.get(c, str))
         for c in CSV_COLUMNS], names=list(CSV_COLUMNS))
    with atomic_path(path) as tmp:
        pq.write_table(table, tmp)
    return True


def make_record(spec: TrialSpec, out: dict[str, Any], fn_name: str, scenario_key: str) -> dict:
    """The stored record of a finished trial: identity from the campaign, measurements from
    the trial function (its own identity fields are not trusted over the campaign's)."""
    fields = out.get("fields") or {}
    record: dict[str, Any] = {
        "schema": RECORD_SCHEMA,
        "key": spec.key,
        "variant": spec.variant,
        "scenario": spec.scenario,
        "start": spec.start,
        "method": spec.method,
        "trial": spec.trial,
        "seed": spec.seed,
        **dict.fromkeys(name for name, _ in MEASUREMENT_FIELDS),
        "status": out["status"],
        "message": out.get("message", ""),
        "log": out.get("log", ""),
    }
    record.update(fields)
    record.update(
        {
            "result": out.get("result"),
            "traceback": out.get("traceback", ""),
            "trial_fn": fn_name,
            "scenario_key": scenario_key,
            "worker": out.get("worker", ""),
            "pid_parent": os.getpid(),
            "finished_utc": utc_now(),
        }
    )
    return record


def utc_now() -> str:
    return _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")
