"""Benchmarks: each module prints measured ratios against a plain scipy baseline run in the same
process. `python -m benchmarks` runs the quick ones; `python -m benchmarks NAME` runs one."""
