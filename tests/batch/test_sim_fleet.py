"""The benchmark fleet's dive: gins simulate glider-noimu --duration 1000 --dive-depth 20."""

from __future__ import annotations

import pytest

from gins.errors import InputError
from gins.sim.simulate import simulate


def test_a_small_dive():
    lg = simulate("glider-noimu", duration=1000, seed=1, dive_depth=20)
    depth = -lg["truth"]["alt"].to_numpy()
    # deeper than planned by the angle of attack's steeper path (measured 22.3 m)
    assert 21 <= depth.max() <= 24
    assert "1 dive(s) planned to 20 m" in lg.meta["sim.notes"]
    t0 = lg["truth"]["t"].to_numpy()[0]
    under = (lg["truth"]["t"].to_numpy()[depth > 0.3] - t0) / 1e9
    fixes = (lg["gps"]["t"].to_numpy() - t0) / 1e9
    # 5 min at the surface, a dive of some 5.5 min (measured: under 332-659 s), then the surface
    assert 300 <= under[0] <= 360 and 280 <= under[-1] - under[0] <= 380
    assert (fixes < under[0]).sum() >= 5 and (fixes > under[-1]).sum() >= 5   # fixes before and after


def test_dive_depth_bounds():
    with pytest.raises(InputError, match="dive depth"):
        simulate("glider-noimu", duration=1000, dive_depth=5)
    with pytest.raises(InputError, match="--dive-depth apply to the glider scenarios only"):
        simulate("trolley-line", dive_depth=20)
