"""Pools `eval-map --json` scores over houses, for the mapping scripts' tables (storeys.sh,
real_graphs.sh, mapping_5_1.sh, capture_effects.sh): the counts summed, the worst house's F1, and
precision, recall and F1 of the sums."""
import json

KEYS = ["true_edges", "predicted_edges", "correct_edges", "paths", "paths_traversable",
        "storey_paths", "storey_paths_traversable", "connected_pairs", "connected_pairs_both"]


def pooled(files):
    """The summed counts of the score files, their worst F1 and the scores themselves."""
    scores = [json.load(open(f)) for f in files]
    tot = {k: sum(sc[k] for sc in scores) for k in KEYS}
    worst = min((sc["f1"] for sc in scores), default=1.0)
    return tot, worst, scores


def prf(tot):
    """Precision, recall and F1 of summed counts (0 where there is nothing to divide)."""
    p = tot["correct_edges"] / max(tot["predicted_edges"], 1)
    r = tot["correct_edges"] / max(tot["true_edges"], 1)
    return p, r, 2 * p * r / (p + r) if p + r else 0.0
