"""Evaluation of policies.

* :mod:`.closed_loop` — run a policy on seeded worlds and report the paper's metrics
  (``mrpp evaluate``).
* :mod:`.worlds` — the evaluation worlds and the episode loop of one process.
* :mod:`.workers` — the worker processes of a closed-loop evaluation.
* :mod:`.offline` — open-loop accuracy on a data-set split (stored states, no rollout).
* :mod:`.diagnostics` — does a GNN hear its neighbours? Measurements on team snapshots.
"""
