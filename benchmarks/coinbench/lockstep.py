"""Two DQN loops in lockstep: the recipe's loop for two configurations in one process, each
in its own thread, taking turns one env step at a time, with each loop's CPU time read
from its own thread's clock.

On a shared machine whose speed drifts over seconds to minutes, two runs one after the
other can differ by more than what they compare. In lockstep both loops meet the same
machine at every step: a slow minute slows both alike, and the ratio of their CPU times
per step is what each loop costs against the other. Only one thread runs at a time (the
other waits for its turn), so a thread's CPU time is its own loop's work. A turn is a
number of env steps (100 by default, a fraction of a second): long enough for a loop's
caches to warm up as in a lone run, short against the machine's drift. The turns are
handed over where both loops call the exploration module's ``step`` once per collected
batch (both configurations need one); the hand-over costs the same on both sides. Both
threads run on one CPU (where the platform can pin threads), so that neither is timed on
a core slower than the other's.

Both loops draw from torch's global random generator, so their draws interleave: each
run is a valid run of its configuration, not the one a lone run with that seed makes
(learning curves are not comparable with other files; costs per step are).

Examples:
    >>> from torchrl_coin.training import DQNConfig
    >>> out = lockstep({"a": DQNConfig(env_id="CartPole-v1", total_steps=300, learning_starts=100),
    ...                 "b": DQNConfig(env_id="CartPole-v1", total_steps=300, learning_starts=100,
    ...                                strategy="egreedy")})
    >>> out["a"]["steps"], out["b"]["steps"]
    (300, 300)
"""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Callable
from typing import Any

__all__ = ["add_lockstep_options", "lockstep", "lockstep_loops"]


def add_lockstep_options(parser: Any, what: str) -> None:
    """Adds ``--lockstep`` (``what`` runs in lockstep) and ``--turn-steps`` to a
    benchmark's ``argparse`` parser."""
    parser.add_argument(
        "--lockstep",
        action="store_true",
        help=f"{what} at once in one process, taking turns of --turn-steps env steps, each "
        "timed by its own thread's CPU clock (robust to a machine whose speed drifts)",
    )
    parser.add_argument("--turn-steps", type=int, default=100)


class _Turns:
    """Whose turn it is: each side's thread runs only on its turn and hands it on to the
    next side when its turn's env steps are taken; a side that has finished no longer
    takes turns."""

    def __init__(self, names: list[str]) -> None:
        self.names = names
        self.turn = 0
        self.done: set[str] = set()
        self.cond = threading.Condition()

    def wait(self, name: str) -> None:
        with self.cond:
            self.cond.wait_for(lambda: self.names[self.turn] == name)

    def hand_on(self, name: str, finished: bool = False) -> None:
        with self.cond:
            if finished:
                self.done.add(name)
            if len(self.done) < len(self.names):
                nxt = self.turn
                for _ in self.names:
                    nxt = (nxt + 1) % len(self.names)
                    if self.names[nxt] not in self.done:
                        break
                self.turn = nxt
            self.cond.notify_all()


def lockstep(
    configs: dict[str, Any], *, turn_steps: int = 100, from_step: int | None = None
) -> dict[str, dict]:
    """Runs ``train_dqn`` for each ``{name: DQNConfig}`` in lockstep (the same number of
    steps each), ``turn_steps`` env steps per turn (each loop's caches warm up within its
    turn, as in a lone run; a turn is a fraction of a second); returns per name the thread
    CPU seconds of the whole run and after env step ``from_step`` (default: each config's
    ``learning_starts``), the steps taken, CPU microseconds per step after ``from_step``
    and the run's episodes and iterations.
    """
    import torchrl_coin.training.dqn as dqn

    steps = {c.total_steps for c in configs.values()}
    if len(steps) != 1:
        raise ValueError(f"lockstep: the runs must take the same steps, got {sorted(steps)}.")
    build = dqn.build_pipeline
    ticks = threading.local()  # the tick of the loop the current thread runs

    def instrumented(config):
        p = build(config)
        if p.explore is None:
            raise ValueError("lockstep: each configuration needs an exploration module.")
        explore_step, tick = p.explore.step, ticks.tick

        def step_and_tick(n: int = 1, *args, **kwargs):
            out = explore_step(n, *args, **kwargs)
            tick(n)
            return out

        p.explore.step = step_and_tick
        return p

    def loop_of(name: str) -> Callable[[Callable[[int], None]], dict]:
        def loop(tick: Callable[[int], None]) -> dict:
            ticks.tick = tick
            res = dqn.train_dqn(configs[name])
            return {"episodes": len(res.episode_returns), "iterations": res.iterations}

        return loop

    from_steps = {
        name: config.learning_starts if from_step is None else from_step
        for name, config in configs.items()
    }
    dqn.build_pipeline = instrumented
    try:
        return lockstep_loops(
            {name: loop_of(name) for name in configs}, turn_steps=turn_steps, from_step=from_steps
        )
    finally:
        dqn.build_pipeline = build


def lockstep_loops(
    loops: dict[str, Callable[[Callable[[int], None]], dict]],
    *,
    turn_steps: int = 100,
    from_step: int | dict[str, int] = 0,
) -> dict[str, dict]:
    """Runs each ``{name: loop}`` in lockstep, each in its own thread: ``loop(tick)``
    runs a whole training loop and calls ``tick(n)`` after each ``n`` env steps (once per
    collected batch), where the turn passes to the next loop once ``turn_steps`` have
    been taken; it returns a dict of its results. Returns per name those results and the
    thread CPU seconds of the whole run and after env step ``from_step`` (one for all, or
    per name), the steps taken and CPU microseconds per step after ``from_step``.

    Examples:
        >>> def loop(tick):
        ...     for _ in range(5):
        ...         tick(10)
        ...     return {}
        >>> out = lockstep_loops({"a": loop, "b": loop}, turn_steps=20, from_step=10)
        >>> out["a"]["steps"], out["b"]["steps"]
        (50, 50)
    """
    if not isinstance(turn_steps, int) or turn_steps < 1:
        raise ValueError(f"lockstep: turn_steps must be an integer >= 1, got {turn_steps!r}.")
    names = list(loops)
    starts = from_step if isinstance(from_step, dict) else dict.fromkeys(names, from_step)
    turns = _Turns(names)
    results: dict[str, dict] = {}
    errors: list[BaseException] = []

    def side(name: str) -> None:
        clock: dict[str, Any] = {"steps": 0, "marked": None, "turn_ends": turn_steps}

        def tick(n: int) -> None:
            clock["steps"] += n
            if clock["marked"] is None and clock["steps"] >= starts[name]:
                clock["marked"] = (time.thread_time(), clock["steps"])
            if clock["steps"] >= clock["turn_ends"]:
                clock["turn_ends"] = clock["steps"] + turn_steps
                turns.hand_on(name)
                turns.wait(name)

        turns.wait(name)
        t0 = time.thread_time()
        try:
            out = loops[name](tick)
            t1 = time.thread_time()
            marked, at = (t0, 0) if clock["marked"] is None else clock["marked"]
            after = clock["steps"] - at
            results[name] = {
                "steps": clock["steps"],
                "cpu_s": t1 - t0,
                "cpu_s_after": t1 - marked,
                "us_per_step_after": (t1 - marked) / max(after, 1) * 1e6,
                **out,
            }
        except BaseException as err:  # the other side must not wait forever
            errors.append(err)
        finally:
            turns.hand_on(name, finished=True)

    allowed = _pin_to_one_cpu()  # the threads inherit it: both run on the same core
    try:
        threads = [threading.Thread(target=side, args=(n,), name=f"lockstep-{n}") for n in names]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
    finally:
        if allowed is not None:
            os.sched_setaffinity(0, allowed)
    if errors:
        raise errors[0]
    return results


def _pin_to_one_cpu() -> set[int] | None:
    """Restricts the calling thread (and the threads it starts) to the lowest CPU it may
    run on, so that the loops are not timed on cores of different speeds; returns the CPUs
    allowed before (``None`` where the platform cannot pin)."""
    if not hasattr(os, "sched_setaffinity"):
        return None
    allowed = os.sched_getaffinity(0)
    os.sched_setaffinity(0, {min(allowed)})
    return allowed
