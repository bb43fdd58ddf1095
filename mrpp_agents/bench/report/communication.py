"""Markdown of the communication comparison (:func:`mrpp_agents.bench.communication.compare`):
the verdict of the decision rule, each run's test accuracy, the open-loop differences
and the closed-loop GeoGNN − CNN, every difference with its two-level 95 % interval
(training seeds and test worlds resampled together)."""

from __future__ import annotations

from typing import Any

from mrpp_agents.bench.report.format import fmt, md_table

__all__ = ["render_communication"]

_CLOSED = (
    ("success_rate", "success rate", True),
    ("all_success_rate", "all robots home", True),
    ("flowtime_increase_common", "flowtime increase (robots both brought home)", True),
)


def _diff(d: dict[str, float], percent: bool = True) -> str:
    unit = " pts" if percent else ""
    return (
        f"{fmt(d['value'], percent)} [{fmt(d['ci_low'], percent)}, "
        f"{fmt(d['ci_high'], percent)}]{unit}"
    )


def render_communication(result: dict[str, Any], title: str = "") -> str:
    """The comparison's Markdown section (``title``: its heading, e.g. the data set)."""
    cfg, decision = result["config"], result["decision"]
    steps = cfg["epochs"] * cfg["iterations"]
    out = [f"## {title or 'The comparison'}", ""]
    out += [
        f"**Verdict: {decision['verdict']}** ({decision['reason']}).",
        "",
        f"Recipe: {steps} Adam steps of {cfg['batch_size']} team snapshots, lr {cfg['lr']} "
        f"(ReduceLROnPlateau), weight decay {cfg['weight_decay']}, augmentation {cfg['augment']}, "
        f"encoder {tuple(cfg['encoder_channels'])}, GeoGNN {cfg['hops']} hops; seeds "
        f"{tuple(cfg['seeds'])} (finished per arm: {result['seeds']}); bootstrap "
        f"{cfg['samples']} resamples.",
        "",
        "### Runs (open-loop test accuracy of each run's best-validation checkpoint)",
        "",
    ]
    rows = [
        [
            r["arm"],
            str(r["seed"]),
            fmt(r["best_val_accuracy"]),
            fmt(r["test_accuracy"]),
            fmt(r.get("test_accuracy_no_edges")),
        ]
        for r in result["runs"]
    ]
    out += md_table(["arm", "seed", "best val", "test", "test, edges dropped"], rows)
    out += ["", "### Open loop: candidate − baseline on the same test robots", ""]
    rows = [
        [label, _diff(d["accuracy"]), _diff(d["accuracy_2cm"]), _diff(d["regret_m"], False)]
        for label, d in result["open_loop"].items()
    ]
    out += md_table(["difference", "accuracy", "accuracy within 2 cm", "regret (m)"], rows)
    closed = result.get("closed_loop")
    if closed:
        d = closed["geognn - cnn"]
        out += [
            "",
            f"### Closed loop: GeoGNN − CNN on the same {closed['maps']} worlds, every "
            f"seed's network (seeds {closed['seeds']}), safe execution",
            "",
        ]
        out += md_table(["metric", "GeoGNN − CNN"], [[n, _diff(d[k], p)] for k, n, p in _CLOSED])
    return "\n".join(out) + "\n"
