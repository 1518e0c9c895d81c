"""Benchmark environments. Submodules import their simulators lazily (see `stl_bench.envs.vec`)."""
