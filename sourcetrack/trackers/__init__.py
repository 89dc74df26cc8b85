"""Search methods behind one protocol (``base.Tracker``) and a registry."""

from sourcetrack.trackers.base import (
    SCI,
    Tracker,
    TrackerContext,
    available_methods,
    make_tracker,
    method_label,
    register,
)

__all__ = ["SCI", "Tracker", "TrackerContext", "available_methods", "make_tracker", "method_label",
           "register"]
