"""Control smoothness: log dimensionless jerk, jerk spikes and velocity discontinuities.

- :mod:`.motion`: the trajectory a command asks for (:func:`commanded_motion`: delta and
  velocity commands summed up; the kernels below read positions);
- :mod:`.scales`: the dataset's per-dimension jerk, speed and step units
  (:func:`smoothness_scales`, :class:`SmoothnessScales`);
- :mod:`.ldlj`: log dimensionless jerk per episode and over windows;
- :mod:`.spikes` (with :mod:`.spike_events` and :mod:`.suspects`): jerk spikes;
- :mod:`.velocity`: velocity discontinuities.

The kernels run over cache-sized blocks of whole episodes (``metrics/_blocks.py``,
``metrics/_columns.py``); the rules and their reasons are in docs/metrics.md.
"""

from calibra_engine.metrics.smoothness.ldlj import ldlj, ldlj_segments, ldlj_windowed
from calibra_engine.metrics.smoothness.motion import VELOCITY_CONTROLS, commanded_motion
from calibra_engine.metrics.smoothness.scales import SmoothnessScales, smoothness_scales
from calibra_engine.metrics.smoothness.spike_events import (
    JerkSpikes,
    impulse_heights,
    jerk_thresholds,
)
from calibra_engine.metrics.smoothness.spikes import jerk_spikes
from calibra_engine.metrics.smoothness.velocity import (
    VelocityDiscontinuities,
    velocity_discontinuities,
)

__all__ = [
    "VELOCITY_CONTROLS",
    "JerkSpikes",
    "SmoothnessScales",
    "VelocityDiscontinuities",
    "commanded_motion",
    "impulse_heights",
    "jerk_spikes",
    "jerk_thresholds",
    "ldlj",
    "ldlj_segments",
    "ldlj_windowed",
    "smoothness_scales",
    "velocity_discontinuities",
]
