"""Benchmarks and studies of textloc; run each from the repository root as a module (``python -m bench.<path>``).

``bench.speed``: timing against the references; ``bench.studies``: the measurements behind
``docs/studies/``; ``bench/peers/``: the peer detectors (a venv of their own); ``bench.results``
regenerates ``bench/RESULTS.md``; ``bench.fuzz`` is the long fuzz run.
"""
