"""Why a consensus search failed, in words (:attr:`RobustFit.message`): the same text from
the Python loop and the native one."""

from __future__ import annotations


def too_few(n: int, s: int) -> str:
    return f"{n} point(s) with finite coordinates; a minimal sample needs {s}"


def no_valid_model(trials: int) -> str:
    return (f"none of the {trials} samples gave a valid model (repeated, "
            "collinear or otherwise degenerate points)")


def no_consensus(n_in: int, threshold: float, lnfa: float) -> str:
    return (f"the best model's {n_in} point(s) within {threshold:g} px "
            f"are what unstructured data give by chance (log10 NFA = {lnfa:.1f} >= 0): "
            "no structure among the points (outliers only?)")
