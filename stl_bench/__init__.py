"""stl_bench: Meta-world and DMControl benchmarks of STL-PbRL (SAC, PEBBLE, SURF, MRN, RIME, QPA, their STL
variants, SL-SAC and the paper's ablations), with resumable sweeps.

Uses only `go1_stl.pbrl` from the rest of the project. Heavy modules (torch, simulators) are imported
by the submodules that need them, so `stl_bench.envs.metaworld_env` also works where torch is absent.
"""

__version__ = "0.1.0"
