"""DualCOIN arguments from an arm's registered settings.

The arms of the suites were registered as flat settings (``bonus_rule="paper"``,
``eps_b``, ``initial_fraction``, ``start_basis``, ``start_floor``, ``scale_basis``,
``bonus_fraction``, dispersion options); the controller takes them as parts: a bonus rule
object, a start rule and a trigger object. :func:`dual_coin_kwargs` builds the parts so
that each arm computes what it was registered to compute.
"""

from __future__ import annotations

from typing import Any

__all__ = ["dual_coin_kwargs"]

_DISPERSION = {"dispersion_threshold": "threshold", "window": "window"}
_DISPERSION["min_episodes_between"] = "min_episodes_between"


def dual_coin_kwargs(
    spec: dict[str, Any], *, gamma: float, horizon: int, offset: float = 0.0
) -> dict[str, Any]:
    """The constructor keywords of :class:`~torchrl_coin.DualCOIN` for an arm's settings;
    ``offset`` is the RewardOffset's offset at construction (one set there is kept).

    Examples:
        >>> kw = dual_coin_kwargs({"bonus_rule": "paper", "initial_fraction": None},
        ...                       gamma=0.99, horizon=50)
        >>> type(kw["bonus_rule"]).__name__, kw["bonus_rule"].horizon, kw["start"]
        ('DualBonus', 50, 0.1)
    """
    from torchrl_coin.coin import ScaledStart, make_bonus_rule, make_trigger

    out = dict(spec)
    eps_b = out.pop("eps_b", 0.1)
    fraction = out.pop("initial_fraction", 1.0)
    start_options = {
        "basis": out.pop("start_basis", "median"),
        "floor": out.pop("start_floor", 0.5),
        "scale_basis": out.pop("scale_basis", "return"),
    }
    rule = out.pop("bonus_rule", "start")
    if isinstance(rule, str):
        rule = make_bonus_rule(
            rule,
            gamma=gamma,
            horizon=horizon,
            eps_b=eps_b,
            fraction=out.pop("bonus_fraction", 0.5),
            basis=start_options["scale_basis"],
        )
    out["bonus_rule"] = rule
    # the offset starts at eps_b (where the RewardOffset holds none); a scaled start sets it
    # once learning has begun
    initial = None if offset != 0.0 else eps_b
    if fraction is None:
        out["start"] = initial
    else:
        out["start"] = ScaledStart(fraction, initial=initial, **start_options)
    options = {new: out.pop(old) for old, new in _DISPERSION.items() if old in out}
    out["trigger"] = make_trigger(out.get("trigger", "converged"), **options)
    return out
