"""Copy the harness's runs that back the shipped pretrained policies into the package.

Command::

    mrpp bench --preset quick --only table1 --out bench/quick
    python benchmarks/ship_pretrained.py bench/quick

For each name of :data:`mrpp_agents.policies.pretrained.PRETRAINED` it copies ``config.json``,
``best.pt`` and ``test_metrics.json`` of the run ``<bench>/runs/<cell>`` to
``mrpp_agents/policies/pretrained/<name>/`` (the data set path in ``config.json`` is replaced by
the cell name, so no machine path ships), records the copy's ``checksums.json``
(:func:`mrpp_agents.runs.checkpoint.record_checksums`), then checks that the copy loads.
"""

from __future__ import annotations

import argparse
import json
import shutil
from pathlib import Path

from mrpp_agents import load_policy
from mrpp_agents.policies.pretrained import PRETRAINED, PRETRAINED_DIR
from mrpp_agents.runs.checkpoint import BEST_FILE, CHECKSUM_FILE, record_checksums


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("bench", type=Path, help="the harness output folder")
    args = parser.parse_args()
    for name, cell in PRETRAINED.items():
        source = args.bench / "runs" / cell
        target = PRETRAINED_DIR / name
        target.mkdir(exist_ok=True)
        for file in ("best.pt", "test_metrics.json"):
            shutil.copyfile(source / file, target / file)
        config = json.loads((source / "config.json").read_text())
        config["data"]["root"] = f"mrpp bench --preset quick: {cell}"
        (target / "config.json").write_text(json.dumps(config, indent=1, sort_keys=True) + "\n")
        (target / CHECKSUM_FILE).unlink(missing_ok=True)  # the copy's own, not the run's
        record_checksums(target, [BEST_FILE])
        load_policy(target)
        accuracy = json.loads((target / "test_metrics.json").read_text())["test_accuracy"]
        print(f"{name}: {cell} -> {target} (test accuracy {accuracy:.3f})")


if __name__ == "__main__":
    main()
