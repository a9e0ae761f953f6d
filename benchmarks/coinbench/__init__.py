"""The paper's experiments as runnable benchmarks (also behind ``torchrl-coin bridge``)."""
