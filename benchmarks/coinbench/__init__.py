"""The benchmark harness of ``torchrl_coin`` (not installed with the package).

Run from a checkout of the repository through the scripts next to it
(``python benchmarks/dqn_suite.py``, ``bridge.py``, ``table1.py``). Modules:
:mod:`~coinbench.protocol` (the six-domain suite's envs, strategies, loss forms and job
settings), :mod:`~coinbench.planner`, :mod:`~coinbench.runner` (process pool and lock),
:mod:`~coinbench.stats` (IQM, bootstrap CIs on scipy), :mod:`~coinbench.claims`,
:mod:`~coinbench.summary`, :mod:`~coinbench.report` (Markdown), :mod:`~coinbench.plots`,
:mod:`~coinbench.suite_cli`; :mod:`~coinbench.bridge`, :mod:`~coinbench.bridge_report`
and :mod:`~coinbench.table1` for the tabular experiments.
"""
