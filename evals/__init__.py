"""Evaluation side of LG-VLN: the embedded world, datasets, metrics, benchmarks and the ``lgvln`` CLI.

``evals`` is the top floor of the house: it may import ``graph`` and ``rust_tools``, never the reverse.
"""
