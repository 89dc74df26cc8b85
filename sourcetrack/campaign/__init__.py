"""The campaign layer: methods × variants under the dynamic sampling rule, resumable and seeded.

It knows nothing of a method's internals; it calls a trial function and stores the results.
"""

from sourcetrack.campaign.sampling import CellPlan, SamplingRule, plan_cell, sequential_trials
from sourcetrack.campaign.seeds import trial_seed, variant_code
from sourcetrack.campaign.store import CSV_COLUMNS, TrialStore, trial_key
from sourcetrack.campaign.study import CellSummary, StudySummary, run_study

__all__ = [
    "CSV_COLUMNS",
    "CellPlan",
    "CellSummary",
    "SamplingRule",
    "StudySummary",
    "TrialStore",
    "plan_cell",
    "run_study",
    "sequential_trials",
    "trial_key",
    "trial_seed",
    "variant_code",
]
