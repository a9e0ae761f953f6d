"""cProfile of one six-domain suite job (CartPole-v1, seed 0, 6000 steps, no evaluation).

    python benchmarks/profile_suite_job.py [strategy] > benchmarks/results/throughput/profile_suite_job_cartpole.txt

Prints the run's steps/s (under the profiler) and the top functions by cumulative
and by own time. Uses the suite's own job settings (`dqn_suite.job_settings`).
"""

import cProfile
import pstats
import sys

import torch

from coinbench import protocol as dqn_suite
from torchrl_coin.training import train_dqn

torch.set_num_threads(1)
strategy = sys.argv[1] if len(sys.argv) > 1 else "dual-coin"
settings = dict(dqn_suite.job_settings("CartPole-v1", strategy, 0, 6000))
settings["eval_every"] = 0
cfg = dqn_suite.make_config(settings)
profile = cProfile.Profile()
profile.enable()
result = train_dqn(cfg)
profile.disable()
print("steps/s", result.steps_per_second)
stats = pstats.Stats(profile)
stats.sort_stats("cumulative").print_stats(45)
stats.sort_stats("tottime").print_stats(30)
