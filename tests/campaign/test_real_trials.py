"""The real trial function through the study runner: same rows whatever --jobs."""

from __future__ import annotations

import pandas as pd

from sourcetrack.campaign import run_study
from sourcetrack.config import load_scenario, with_overrides
from sourcetrack.trial import SimulatedTrials
from tests.conftest import SCENARIOS


def test_real_trials_identical_for_jobs_1_and_2(tmp_path):
    sc = with_overrides(load_scenario(SCENARIOS / "a.yaml"),
                        {"plume.resolution": 5.0, "tracker.max_time": 200.0}, path="a.yaml")
    frames = []
    for jobs in (1, 2):
        summary = run_study(
            [sc], methods=["proposed", "bessel"], starts=[1], out_dir=tmp_path / f"j{jobs}",
            plumes_dir=tmp_path / "plumes", jobs=jobs, seed=4, min_trials=2, min_successes=0,
            max_trials=2, progress=False, runner=SimulatedTrials(),
        )
        assert summary.errors == 0
        frames.append(pd.read_csv(summary.trials_csv).drop(columns=["wall_s", "log"]))
    pd.testing.assert_frame_equal(frames[0], frames[1])
    assert len(frames[0]) == 4 and set(frames[0]["status"]) == {"ok"}
