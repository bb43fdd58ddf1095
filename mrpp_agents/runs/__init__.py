"""Run directories and what every trainer shares.

* :mod:`.rundir` — the lifecycle of a run directory (atomic commits, resume).
* :mod:`.checkpoint` — checkpoint files, loaded safely and verified against checksums.
* :mod:`.untrusted` — what a file read from a run directory must prove before use.
* :mod:`.runtime` — torch threads and devices.
"""
