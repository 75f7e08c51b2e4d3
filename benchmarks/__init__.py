"""Speed and quality measurements, each a module run from the repository root as a program:

    .venv/bin/python -m benchmarks.NAME --help

Each prints its figures against a baseline measured in the same run (docs name the command
beside every figure they quote). What they share is in ``benchmarks/timing.py``; the plainly
written reference implementations some of them time are in ``reference_impls/``. Not part of the
installed library, which never imports it (setup.cfg, ``[importlinter:*]``).
"""
