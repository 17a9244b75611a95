"""Benchmarks and the ``coilbench`` command: drive :mod:`plants` and :mod:`allocator`."""
