"""How often do Proposed and CIMB choose different waypoints on the same belief?

The README's second-order argument says the two information gains agree to second order in the
cell masses. This measures it: trials are driven by Proposed; at every decision a CIMB tracker
is given Proposed's exact state (belief, last hit, position) and asked for its waypoint. It
prints the disagreement rate overall and once a cell holds more than 5 % of the mass, and how
many Proposed/CIMB trial pairs (same seed) are identical.

    python bench/bench_gain_agreement.py [--scenarios scenarios/a.yaml,...] [--seeds 4]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from sourcetrack.campaign.seeds import trial_seed
from sourcetrack.config import load_scenario
from sourcetrack.sim.store import ensure_plume, load_plume
from sourcetrack.trackers import base
from sourcetrack.trackers.cimb import CIMB
from sourcetrack.trackers.proposed import Proposed
from sourcetrack.trial import run_trial

DECISIONS: list[tuple[bool, float]] = []  # (disagree, largest cell mass)


class _Shadowed(Proposed):
    """Proposed, with a CIMB shadow asked the same question at every decision."""

    name = "proposed_shadowed"

    def __init__(self, context, params=None) -> None:
        super().__init__(context, params)
        self.shadow = CIMB(context, params)

    def next_waypoint(self) -> tuple[float, float]:
        mine = super().next_waypoint()
        self.shadow.set_state(np.array(self.belief), self.last_hit_xy, self.position_xy)
        DECISIONS.append((self.shadow.next_waypoint() != mine, float(self.belief.max())))
        return mine


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenarios", default="scenarios/a.yaml,scenarios/b.yaml,scenarios/c.yaml")
    ap.add_argument("--plumes", type=Path, default=Path("results/plumes"))
    ap.add_argument("--seeds", type=int, default=4, help="trials per variant")
    args = ap.parse_args()
    base._REGISTRY[_Shadowed.name] = _Shadowed
    identical = pairs = 0
    for path in args.scenarios.split(","):
        sc = load_scenario(path)
        plume = load_plume(ensure_plume(sc, args.plumes))
        for start in range(1, len(sc.starts) + 1):
            for k in range(1, args.seeds + 1):
                seed = trial_seed(sc.study.seed, f"{sc.name}-{start}", k)
                p = run_trial(sc, start, _Shadowed.name, seed, plume).to_dict()
                c = run_trial(sc, start, "cimb", seed, plume).to_dict()
                pairs += 1
                identical += all(p[f] == c[f] for f in ("updates", "estimate", "success"))
    d = np.array(DECISIONS, dtype=float)
    peaked = d[d[:, 1] > 0.05]
    print(f"decisions: {len(d)}, Proposed and CIMB disagree in {100 * d[:, 0].mean():.2f} %")
    if len(peaked):
        print(f"once a cell holds > 5 % of the mass: {len(peaked)} decisions, "
              f"{100 * peaked[:, 0].mean():.2f} % disagree")
    print(f"identical Proposed/CIMB trial pairs (same seed): {identical}/{pairs}")


if __name__ == "__main__":
    main()
