"""What every grid-belief method shares: the hit rule, the estimate and the stopping statistic.

A subclass keeps its belief in ``self._belief`` (shape ``grid.shape``, sums to 1) and its
``self.context``/``self.grid``; the rest of the protocol's read side comes from here, so the
posterior mean and the smallest credible intervals (docs/method.md §7) are computed one way for
every method.
"""

from __future__ import annotations

import numpy as np

from sourcetrack.grid import Grid
from sourcetrack.trackers.base import SCI, TrackerContext, is_hit
from sourcetrack.trackers.sci import credible_intervals, posterior_mean, sci_and_mean


class GridBelief:
    context: TrackerContext
    grid: Grid
    _belief: np.ndarray

    def is_hit(self, concentration: float) -> bool:
        return is_hit(concentration, self.context.threshold)

    def estimate(self) -> tuple[float, float]:
        """Posterior-mean source position (m)."""
        return posterior_mean(self._belief, self.grid)

    def sci(self) -> SCI:
        """Smallest credible intervals of the belief's x and y marginals."""
        return credible_intervals(self._belief, self.grid, self.context.sci_mass)

    def sci_and_estimate(self) -> tuple[SCI, tuple[float, float]]:
        """``(sci(), estimate())``: one pass over the belief for both when neither is replaced
        (in a subclass, on the instance, or here), else the two calls (a logged trial reads
        both after every update)."""
        cls = type(self)
        if (cls.sci is _GRID_SCI and cls.estimate is _GRID_ESTIMATE
                and "sci" not in self.__dict__ and "estimate" not in self.__dict__):
            return sci_and_mean(self._belief, self.grid, self.context.sci_mass)
        return self.sci(), self.estimate()

    @property
    def belief(self) -> np.ndarray:
        """The belief as a read-only view."""
        view = self._belief.view()
        view.flags.writeable = False
        return view


_GRID_SCI = GridBelief.sci  # what sci_and_estimate's one pass stands for
_GRID_ESTIMATE = GridBelief.estimate
