"""Independent, plainly written implementations that the tests check the library against and the
benchmarks time it against (PSMNet's cost-volume loop, an exact solution of BSDS's matching).

A top-level package beside the library rather than inside ``tests/`` or ``benchmarks/``, so both
import it the same way (pytest and ``python -m`` both put the repository root on the import path).
It is not installed (setup.cfg lists only the library's packages), and import-linter keeps it
apart in both directions: the library never imports it, and it imports no project package, so a
reference never shares code with what it checks (setup.cfg, ``[importlinter:*]``).
"""
