"""Independent random streams of one scenario, all derived from its ``seed``.

Each random element of a run draws from its own stream, spawned from ``numpy.random.SeedSequence(seed)``
in the fixed order of :data:`STREAMS`, so switching one element on or off (sensor noise, say) does not
change what another draws (the wave phases), and the same seed always gives the same bytes.
"""

from __future__ import annotations

import numpy as np

STREAMS = ("pitch_noise", "rate_noise", "random_moment", "wave_phases", "wave_frequencies")


def generators(seed: int) -> dict[str, np.random.Generator]:
    """One ``numpy.random.Generator`` (PCG64) per name in :data:`STREAMS`."""
    children = np.random.SeedSequence(int(seed)).spawn(len(STREAMS))
    return {name: np.random.Generator(np.random.PCG64(child)) for name, child in zip(STREAMS, children)}
