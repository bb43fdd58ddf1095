"""Policies: the one protocol every team policy follows and the policies behind a name.

* :mod:`.protocol` — :class:`~.protocol.Policy` (scores per live robot, act = argmax),
  the expert, function and torch policies.
* :mod:`.output` — what a policy may return, checked where it returns it.
* :mod:`.rules` — rule baselines that need no learning (``greedy``, ``greedy-safe``).
* :mod:`.safety` — the paper's safe sequential execution around any policy.
* :mod:`.registry` — ``make_policy`` / ``load_policy`` / ``resolve_policy``.
* :mod:`.pretrained` — the checkpoints shipped with the package.
"""
