"""Benchmark cases run side by side with a reference implementation (``lgvln bench``)."""
