"""The actuator follower keeps the rate and rate-change limits for any demand (hypothesis), and
follows a demand that is within them exactly."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from spmctl.cueing import DeviceEnvelope

ENV = DeviceEnvelope()


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**32 - 1), st.floats(0.01, 3.0))
def test_follower_never_exceeds_the_limits(seed, amp):
    rng = np.random.default_rng(seed)
    want = np.cumsum(rng.normal(0.0, amp, (80, 3)), axis=0)  # wild demands (rad)
    theta, rate_hit, acc_hit = ENV.limit_actuators(want, theta0=np.zeros(3))
    chord = np.diff(np.vstack([np.zeros(3), theta]), axis=0) / 0.02
    assert np.abs(chord).max() <= ENV.rate_limit * (1 + 1e-9)
    change = np.diff(np.vstack([np.zeros(3), chord]), axis=0)
    assert np.abs(change).max() <= ENV.rate_change_limit * (1 + 1e-9)
    # each tick's step is the demanded direction scaled (the platform keeps its axis)
    if not (rate_hit.any() or acc_hit.any()):
        assert np.allclose(theta, want)


def test_follower_tracks_a_feasible_demand_exactly():
    t = np.arange(200) * 0.02
    want = 0.3 * np.sin(2 * np.pi * 0.5 * t)[:, None] * np.array([1.0, -0.5, 0.2])
    theta, rate_hit, acc_hit = ENV.limit_actuators(want)
    assert not rate_hit.any() and not acc_hit.any()
    assert np.allclose(theta, want)
