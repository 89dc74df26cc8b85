"""The decision side of a survey: a tracker, a guidance policy and stop rules (no simulator)."""

from sourcetrack.session.guidance import GuidancePolicy, make_guidance, register_guidance
from sourcetrack.session.session import Decision, SearchSession
from sourcetrack.session.stopping import MaxTime, Progress, SciClosed, Stop, StopRule

__all__ = [
    "Decision", "GuidancePolicy", "MaxTime", "Progress", "SciClosed", "SearchSession", "Stop",
    "StopRule", "make_guidance", "register_guidance",
]
