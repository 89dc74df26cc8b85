"""trials.parquet beside trials.csv: the same table, typed; written only with pyarrow."""

from __future__ import annotations

import math

import pandas as pd
import pytest

from sourcetrack.campaign import store
from sourcetrack.outcome import MEASUREMENT_FIELDS, TRIALS_CSV_COLUMNS
from tests.campaign.test_study import study

TYPES = {"start": int, "trial": int, "seed": int, **dict(MEASUREMENT_FIELDS)}


def _parse(text: str, typ: type):
    """A trials.csv cell as the value trials.parquet must hold (empty: missing)."""
    if text == "":
        return None
    if typ is bool:
        return {"True": True, "False": False}[text]
    if typ is int:
        return int(text)
    if typ is float:
        return float(text)
    return text


def _same(got, want) -> bool:
    if want is None:
        return got is None
    if isinstance(want, float) and math.isnan(want):
        return isinstance(got, float) and math.isnan(got)
    return type(got) is type(want) and got == want


def test_parquet_reads_back_equal_to_the_csv(tmp_path):
    pq = pytest.importorskip("pyarrow.parquet")
    summary = study(tmp_path, methods=["explode", "all", "coin"])
    csv_path = summary.trials_csv
    parquet_path = csv_path.with_suffix(".parquet")
    assert parquet_path.is_file() and not list(csv_path.parent.glob(".*parquet*"))
    csv = pd.read_csv(csv_path, dtype=str, keep_default_na=False)
    table = pq.read_table(parquet_path)
    assert tuple(table.column_names) == TRIALS_CSV_COLUMNS == tuple(csv.columns)
    assert table.num_rows == len(csv) > 0
    assert str(table.schema.field("success").type) == "bool"
    assert str(table.schema.field("seed").type) == "int64"
    assert str(table.schema.field("error_m").type) == "double"
    rows = table.to_pylist()
    assert any(r["status"] == "error" for r in rows)  # missing outcomes are exercised
    for i, r in enumerate(rows):
        for c in TRIALS_CSV_COLUMNS:
            want = _parse(csv[c].iloc[i], TYPES.get(c, str))
            got = r[c]
            if want is None and TYPES.get(c, str) is str:
                assert got in (None, ""), (i, c, got)
            else:
                assert _same(got, want), (i, c, got, want)
    # pandas reads it too, with the CSV's row order
    frame = pd.read_parquet(parquet_path)
    assert frame["key"].tolist() == csv["key"].tolist()


def test_without_pyarrow_no_parquet_and_a_stale_one_is_removed(tmp_path, monkeypatch):
    stale = tmp_path / "trials.parquet"
    stale.write_bytes(b"old")
    import builtins

    real_import = builtins.__import__

    def no_pyarrow(name, *args, **kwargs):
        if name.startswith("pyarrow"):
            raise ImportError("no pyarrow")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_pyarrow)
    store.write_trials_csv(tmp_path / "trials.csv", [])
    assert (tmp_path / "trials.csv").read_text().startswith("variant,")
    assert not stale.exists()


def test_a_record_emptied_by_a_machine_crash_reads_as_missing(tmp_path):
    """Records are renamed into place without an fsync: after a crash of the machine one may
    be empty, and must then count as not run (its trial reruns), never as a result."""
    s = store.TrialStore(tmp_path)
    s.put({"key": "k1", "status": "ok", "success": True})
    assert s.get("k1") is not None
    s.record_path("k1").write_bytes(b"")
    with pytest.warns(UserWarning, match="unreadable trial record"):
        assert s.get("k1") is None


@pytest.mark.parametrize("typ, values", [
    (bool, [True, None, False, True, None, False, False, True, True]),
    (int, [3, None, -2**62, 0, None]),
    (float, [1.5, None, float("nan"), -0.0, float("inf"), None]),
    (str, ["a", None, "", "ümlaut ✓", "x" * 300, None]),
    (float, []),
    (str, [None, None]),
    (int, [1, 2, 3]),
])
def test_arrow_array_equals_pyarrows_own_conversion(typ, values):
    pa = pytest.importorskip("pyarrow")
    arrow_type = {bool: pa.bool_(), int: pa.int64(), float: pa.float64(), str: pa.string()}
    got = store.arrow_array(pa, values, typ)
    got.validate(full=True)
    want = pa.array(values, type=arrow_type[typ])
    assert got.type == want.type and got.null_count == want.null_count
    assert got.equals(want) or all(  # NaN != NaN in equals(): compare the Python values
        _same(g, w) for g, w in zip(got.to_pylist(), want.to_pylist(), strict=True))


def test_writing_trials_parquet_does_not_import_pandas(tmp_path):
    """pyarrow's ``pa.array`` imports pandas (0.3 s) to test its argument: the study writes
    trials.parquet without it, so that no run waits for pandas before or after its trials."""
    pytest.importorskip("pyarrow")
    import subprocess
    import sys

    code = (
        "import sys\n"
        "from sourcetrack.campaign import store\n"
        "rec = {'variant': 'a-1', 'scenario': 'a', 'start': 1, 'method': 'm', 'trial': 1,\n"
        "       'seed': 5, 'status': 'ok', 'success': True, 'error_m': 1.5, 'key': 'k'}\n"
        "store.import_parquet_writer()\n"
        f"store.write_trials_csv({str(tmp_path / 'trials.csv')!r}, [rec])\n"
        "print('pandas' in sys.modules)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True)
    assert (tmp_path / "trials.parquet").is_file()
    assert out.stdout.strip() == "False"
