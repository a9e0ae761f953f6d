"""The tabular bridge's terminal modes (``benchmarks/bridge_terminal.py``): the mechanism
the ending floor is for, on a short run, and the mode selection's checks."""

import bridge_terminal
import pytest


def test_plain_stops_at_the_first_goal_and_the_ending_floor_goes_on(monkeypatch):
    """H=15 deterministic, start 0.5: the plain offset ends at the nearer +10 goal, the
    floored capped value (a found goal charged the best ending found) at +30."""
    monkeypatch.setattr(bridge_terminal, "EPISODES", 300)
    monkeypatch.setattr(bridge_terminal, "SEEDS", 2)
    out = bridge_terminal.run(
        15, 0.0, False, 2000, bonus="start", start=0.5, modes=("plain", "capped-ending")
    )
    assert set(out) == {"plain", "capped-ending"}
    assert out["plain"][:, -100:].mean().item() == pytest.approx(10.0)
    assert out["capped-ending"][:, -100:].mean().item() == pytest.approx(30.0)


def test_unknown_or_no_modes_are_refused():
    with pytest.raises(ValueError, match="modes must be among"):
        bridge_terminal.run(7, 0.0, False, 10, modes=("plain", "optimistic"))
    with pytest.raises(ValueError, match="modes must be among"):
        bridge_terminal.run(7, 0.0, False, 10, modes=())
