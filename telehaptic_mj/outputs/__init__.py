"""What runs leave behind: recordings, trace files, figures, the report, the benchmark.

Imports the engine, experiments, studies, sweeps, the link and everything below them; never
:mod:`telehaptic_mj.cli`.
"""
