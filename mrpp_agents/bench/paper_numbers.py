"""The MRPP-GeoGNN paper's Tables I–III, transcribed as printed.

Source: ``shared/paper/mrpp-geognn-paper.tex``, section "Experiments" (lines ~189–366).

* **Table I** (``\\label{table:acc}``, lines ~232–260): test accuracy of CNN, GraphSAGE,
  MAGAT, g-GNN and GeoGNN with 1/2/3 hops on the four expert data sets
  ``simple-grid``, ``simple-random``, ``complex-grid``, ``complex-random``; caption
  ``r_COM = 5``. Accuracy is printed as a fraction and kept as such. Protocol (section
  "Model training and testing details"): every model is trained 5 times and the
  *maximum* test accuracy is reported.
* **Table II** (``\\label{table:flowtime}``, lines ~262–289): flowtime increase and
  success rate on 500 random maps (15 robots) per map type, simple and complex, in ROS,
  per model and hops. FT is printed in **percent** (``42.9``); it is stored here as a
  **fraction** (``0.429``) so that it compares directly with our
  ``flowtime_increase_*`` summaries. SR is printed as a fraction and kept as such.
* **Table III** (``\\label{table:Ablation_Study}``, lines ~323–346): ablation of the
  edge basis in GeoGNN's interaction layer at hop = 2 — "w.o. Nghb" (our ``"none"``),
  "w. RBF" (``"rbf"``), "w. BBF-SBF" (``"bbf-sbf"``, the full model) — with Acc, FT
  (printed in percent, stored as a fraction) and SR for "Simple Map" and "Complex
  Map". Our ``"fourier"`` variant has no paper number.

Model names are mapped to ours: CNN → ``cnn``, GraphSAGE → ``graphsage``, MAGAT →
``magat``, g-GNN → ``ggnn``, GeoGNN → ``geognn``.

Ambiguities found while transcribing:

* CNN has no interaction layer; the paper prints its number in the "1hop" column and
  "-" for 2 and 3 hops. It is stored under ``hops=1`` only; :func:`table1` and
  :func:`table2` map any ``hops`` of ``cnn`` (0, 1 or ``None``) to that entry.
* Table II's header calls the metric "FI" and its caption "Flowtime Increase (%)";
  the metric section calls it FT, ``avg((l − l_expert)/l_expert)`` "on all robots
  across all maps", without saying whether robots that failed to reach their goal
  enter the mean (their path length is not a finished path). We compare the paper's FT
  against our ``flowtime_increase_success`` (mean over robots that reached their goal)
  and also report ``flowtime_increase_all``.
* Table III says "Simple Map"/"Complex Map" but not which robot distribution. Its Acc
  of the full model (0.827 / 0.806) equals Table I's GeoGNN 2-hop accuracy on
  ``simple-random`` / ``complex-random``, and its FT/SR (32.7 % / 0.705, 39.2 % /
  0.679) equal Table II's GeoGNN 2-hop entries — so the accuracies are keyed by the
  random-distribution data sets and FT/SR by map type.
* The text says GeoGNN has "the highest reach rate 71.9 % when hop=3" (simple) and
  "68.8 % when hop=1" (complex); both agree with Table II. The data-set paragraph also
  mentions a ``D_row`` data set that appears in no table.
* Table II's bold entries (best per column) are not stored; they can be recomputed.
"""

from __future__ import annotations

DATASETS: tuple[str, ...] = ("simple-grid", "simple-random", "complex-grid", "complex-random")
"""Table I's data sets, in the paper's column order."""

MAP_TYPES: tuple[str, ...] = ("simple", "complex")
"""Table II's map types, in the paper's column order."""

MODELS: tuple[str, ...] = ("cnn", "graphsage", "magat", "ggnn", "geognn")
"""The paper's models (our names), in the paper's row order."""

HOPS: tuple[int, ...] = (1, 2, 3)
"""The hop counts of Tables I and II."""

VARIANTS: tuple[str, ...] = ("none", "rbf", "bbf-sbf")
"""Table III's edge-basis variants (our names), in the paper's row order."""

PAPER_MODEL_NAMES: dict[str, str] = {
    "cnn": "CNN",
    "graphsage": "GraphSAGE",
    "magat": "MAGAT",
    "ggnn": "g-GNN",
    "geognn": "GeoGNN",
}
"""Our model name → the name printed in the paper."""

PAPER_VARIANT_NAMES: dict[str, str] = {
    "none": "w.o. Nghb",
    "rbf": "w. RBF",
    "bbf-sbf": "w. BBF-SBF",
    "fourier": "w. Fourier (ours only)",
}
"""Our edge-basis name → the row label printed in Table III."""

# Rows as printed: model → {dataset: (1hop, 2hops, 3hops)}, None where the paper prints "-".
_TABLE1_ROWS: dict[str, dict[str, tuple[float | None, float | None, float | None]]] = {
    "cnn": {
        "simple-grid": (0.786, None, None),
        "simple-random": (0.780, None, None),
        "complex-grid": (0.775, None, None),
        "complex-random": (0.764, None, None),
    },
    "graphsage": {
        "simple-grid": (0.835, 0.830, 0.818),
        "simple-random": (0.810, 0.805, 0.807),
        "complex-grid": (0.802, 0.805, 0.798),
        "complex-random": (0.791, 0.784, 0.788),
    },
    "magat": {
        "simple-grid": (0.821, 0.824, 0.819),
        "simple-random": (0.799, 0.804, 0.806),
        "complex-grid": (0.783, 0.776, 0.789),
        "complex-random": (0.781, 0.769, 0.784),
    },
    "ggnn": {
        "simple-grid": (0.827, 0.831, 0.833),
        "simple-random": (0.808, 0.813, 0.803),
        "complex-grid": (0.799, 0.784, 0.805),
        "complex-random": (0.790, 0.800, 0.792),
    },
    "geognn": {
        "simple-grid": (0.840, 0.847, 0.850),
        "simple-random": (0.819, 0.827, 0.825),
        "complex-grid": (0.810, 0.811, 0.817),
        "complex-random": (0.793, 0.806, 0.805),
    },
}

TABLE1: dict[tuple[str, str, int], float] = {
    (dataset, model, hops): acc
    for model, per_dataset in _TABLE1_ROWS.items()
    for dataset, values in per_dataset.items()
    for hops, acc in zip(HOPS, values)
    if acc is not None
}
"""Table I: ``TABLE1[(dataset, model, hops)]`` = test accuracy (fraction; best of 5 runs)."""

# Rows as printed: model → {map_type: (FT% 1/2/3 hops, SR 1/2/3 hops)}.
_TABLE2_ROWS: dict[str, dict[str, tuple[tuple, tuple]]] = {
    "cnn": {
        "simple": ((42.9, None, None), (0.656, None, None)),
        "complex": ((47.4, None, None), (0.631, None, None)),
    },
    "graphsage": {
        "simple": ((34.9, 36.1, 36.5), (0.692, 0.684, 0.680)),
        "complex": ((40.2, 42.1, 44.7), (0.660, 0.648, 0.651)),
    },
    "magat": {
        "simple": ((36.1, 38.4, 37.3), (0.653, 0.662, 0.687)),
        "complex": ((43.1, 44.5, 45.8), (0.645, 0.664, 0.656)),
    },
    "ggnn": {
        "simple": ((34.2, 35.9, 37.2), (0.689, 0.697, 0.690)),
        "complex": ((38.6, 42.2, 39.9), (0.658, 0.673, 0.669)),
    },
    "geognn": {
        "simple": ((34.4, 32.7, 33.0), (0.700, 0.705, 0.719)),
        "complex": ((39.7, 39.2, 38.8), (0.688, 0.679, 0.680)),
    },
}

TABLE2: dict[tuple[str, str, int], dict[str, float]] = {
    (map_type, model, hops): {"success_rate": sr, "flowtime_increase": round(ft / 100.0, 6)}
    for model, per_map in _TABLE2_ROWS.items()
    for map_type, (fts, srs) in per_map.items()
    for hops, ft, sr in zip(HOPS, fts, srs)
    if ft is not None and sr is not None
}
"""Table II: ``TABLE2[(map_type, model, hops)]`` = ``{"success_rate": SR, "flowtime_increase":
FT}``, both fractions (FT printed in percent in the paper, divided by 100 here)."""

TABLE3: dict[tuple[str, str], float] = {
    ("simple-random", "none"): 0.800,
    ("simple-random", "rbf"): 0.811,
    ("simple-random", "bbf-sbf"): 0.827,
    ("complex-random", "none"): 0.786,
    ("complex-random", "rbf"): 0.794,
    ("complex-random", "bbf-sbf"): 0.806,
}
"""Table III accuracy at hop = 2: ``TABLE3[(dataset, variant)]`` = accuracy (fraction).
"Simple Map"/"Complex Map" are keyed as ``simple-random``/``complex-random`` (see the
module docstring)."""

TABLE3_HOPS: int = 2
"""The hop count of every Table III entry."""

TABLE3_ROLLOUT: dict[tuple[str, str], dict[str, float]] = {
    ("simple", "none"): {"flowtime_increase": 0.356, "success_rate": 0.678},
    ("simple", "rbf"): {"flowtime_increase": 0.345, "success_rate": 0.688},
    ("simple", "bbf-sbf"): {"flowtime_increase": 0.327, "success_rate": 0.705},
    ("complex", "none"): {"flowtime_increase": 0.424, "success_rate": 0.660},
    ("complex", "rbf"): {"flowtime_increase": 0.416, "success_rate": 0.654},
    ("complex", "bbf-sbf"): {"flowtime_increase": 0.392, "success_rate": 0.679},
}
"""Table III closed-loop columns at hop = 2: ``TABLE3_ROLLOUT[(map_type, variant)]`` =
``{"flowtime_increase": FT, "success_rate": SR}`` (FT printed in percent, stored as a
fraction)."""

TABLE3_DATASET_OF_MAP: dict[str, str] = {"simple": "simple-random", "complex": "complex-random"}
"""Which data set Table III's accuracy column of each map type corresponds to."""


def _paper_hops(model: str, hops: int | None) -> int | None:
    """CNN has no interaction layer: the paper prints it in the 1-hop column."""
    if model == "cnn" and hops in (None, 0, 1):
        return 1
    return hops


def table1(dataset: str, model: str, hops: int | None) -> float | None:
    """The paper's Table I accuracy for a cell, or ``None`` where it prints none."""
    return TABLE1.get((dataset, model, _paper_hops(model, hops)))


def table2(map_type: str, model: str, hops: int | None) -> dict[str, float] | None:
    """The paper's Table II ``{"success_rate", "flowtime_increase"}`` for a cell, or ``None``."""
    return TABLE2.get((map_type, model, _paper_hops(model, hops)))


def table3(dataset: str, variant: str, hops: int | None = TABLE3_HOPS) -> float | None:
    """The paper's Table III accuracy (hop = 2 only), or ``None``."""
    if hops is not None and hops != TABLE3_HOPS:
        return None
    return TABLE3.get((dataset, variant))


def table3_rollout(map_type: str, variant: str, hops: int | None = TABLE3_HOPS) -> dict | None:
    """The paper's Table III ``{"flowtime_increase", "success_rate"}`` (hop = 2 only), or ``None``."""
    if hops is not None and hops != TABLE3_HOPS:
        return None
    return TABLE3_ROLLOUT.get((map_type, variant))
