"""Live mode (issue 28): a CAN bus or a pickup stream tracked as it arrives.

One time-stamped stream from any number of sources (:mod:`.sources`: a python-can interface, a
replay of a log at real time or faster, an edge-timestamp source), processed incrementally with
bounded memory (:mod:`.speed`: pulses → speed on a ring buffer of edges, the tooth spacing
learned over the first revolutions then frozen; :mod:`.detect`: run detection as the data
arrives; :mod:`.orders`: one order-map column per completed rpm increment and the short-window
order cut), the calibrated model's like-for-like prediction simulated beside it in a worker
process (:mod:`.prediction`), logged to the rerun viewer (:mod:`.viewer`) and saved as an MCAP
test log as it arrives (:mod:`.save`). :mod:`.session` composes them; at each run's end the run
is tracked offline with the same :class:`~torsion.ingest.tracking.settings.TrackingSettings`
as ``torsion track``. The user's guide: ``docs/live.md``.
"""

from .clock import ManualClock, SystemClock
from .session import LiveSession, LiveSettings

__all__ = ["LiveSession", "LiveSettings", "ManualClock", "SystemClock"]
