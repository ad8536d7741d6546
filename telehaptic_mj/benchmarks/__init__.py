"""Benchmarks: the loop timed against the same physics stepped bare, start-up, batches and a
recording. Above :mod:`telehaptic_mj.outputs` because it times a recording; nothing here
prints (:mod:`telehaptic_mj.cli.bench` does)."""
