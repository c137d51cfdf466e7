"""Accuracy metrics of estimated blobs and joints against ground truth (issue 3).

Pure functions on arrays; ``bench/accuracy.py`` runs them on rendered sessions. Inputs
follow ``conventions``: positions in metres, world frame, frame axis first, then joint
(or blob), then coordinate; NaN means "no estimate". Errors come back in metres from
:func:`joint_errors`; every *summary* (dicts) is in centimetres, with the unit in the key
(``median_cm``) so that a figure never travels without it.

Definitions
    * Position error of a joint in a frame: the Euclidean distance between estimate and
      truth. It is NaN (missing) when either has a NaN coordinate.
    * Coverage: the fraction of frames whose error is finite (the estimate exists where
      the truth does). Medians and percentiles are over the finite errors only.
    * MPJPE: the mean of the position error over all finite (frame, joint) entries of a
      joint subset (default ``LIMB_JOINTS``); the fraction of missing entries is reported
      beside it, since a pipeline that gives up on hard frames would otherwise look better.
    * Swap: see :func:`swap_flags`.
"""

from __future__ import annotations

from typing import Final, Sequence

import numpy as np

from blobmocap.conventions import BLOBS, JOINTS, LIMB_JOINTS

#: A pair is counted as swapped only when swapping improves the summed error by more
#: than this (m), so that noise about a near-symmetric pose (feet together) is no swap.
SWAP_MARGIN_M: Final[float] = 0.02
#: The left/right pairs checked for swaps: name -> (left joint, right joint).
SWAP_PAIRS: Final[dict[str, tuple[str, str]]] = {
    "hands": ("left_wrist", "right_wrist"),
    "feet": ("left_ankle", "right_ankle"),
}

_CM_PER_M: Final[float] = 100.0


def _check_points(name: str, a: np.ndarray) -> np.ndarray:
    a = np.asarray(a, dtype=np.float64)
    if a.ndim != 3 or a.shape[2] != 3:
        raise ValueError(f"{name}: expected (F, N, 3), got {a.shape}")
    return a


def joint_errors(est: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """Per-frame, per-point 3-D position error.

    Parameters
    ----------
    est : (F, J, 3) float, m. Estimated positions; NaN where not estimated.
    truth : (F, J, 3) float, m. Ground truth, same order.

    Returns
    -------
    err : (F, J) float64, m. ``|est - truth|``; NaN where ``est`` or ``truth`` has a NaN.

    Works for any points (joints or blobs).
    """
    est = _check_points("est", est)
    truth = _check_points("truth", truth)
    if est.shape != truth.shape:
        raise ValueError(f"est and truth: expected the same (F, J, 3) shape, got {est.shape} and {truth.shape}")
    # NaN propagates through the norm, so a missing coordinate gives a missing error.
    return np.sqrt(np.sum((est - truth) ** 2, axis=2))


def _stats_cm(e: np.ndarray) -> dict[str, float | int]:
    """median / p95 / mean (cm), coverage and counts of one error column e (F,) m."""
    finite = np.isfinite(e)
    n = int(e.size)
    n_ok = int(finite.sum())
    if n_ok:
        v = e[finite] * _CM_PER_M
        med, p95, mean = float(np.median(v)), float(np.percentile(v, 95)), float(np.mean(v))
    else:
        med = p95 = mean = float("nan")
    return {
        "median_cm": med,
        "p95_cm": p95,
        "mean_cm": mean,
        "coverage": n_ok / n if n else float("nan"),
        "frames": n,
        "frames_finite": n_ok,
    }


def _check_err(err: np.ndarray, names: Sequence[str]) -> np.ndarray:
    err = np.asarray(err, dtype=np.float64)
    if err.ndim != 2 or err.shape[1] != len(names):
        raise ValueError(f"err: expected (F, {len(names)}) for {len(names)} names, got {err.shape}")
    return err


def summarise_joint_errors(err: np.ndarray, names: Sequence[str] = JOINTS) -> dict[str, dict[str, float | int]]:
    """Per-joint summary of errors.

    Parameters
    ----------
    err : (F, J) float, m. From :func:`joint_errors`; NaN = missing.
    names : J names, in the column order of ``err``.

    Returns
    -------
    ``{name: {"median_cm", "p95_cm", "mean_cm", "coverage", "frames", "frames_finite"}}``;
    median, 95th percentile and mean over the finite errors, in cm (NaN when none is
    finite); ``coverage`` = finite frames / frames (NaN for zero frames).
    """
    err = _check_err(err, names)
    return {name: _stats_cm(err[:, j]) for j, name in enumerate(names)}


def mpjpe(err: np.ndarray, names: Sequence[str] = JOINTS, subset: Sequence[str] = LIMB_JOINTS) -> dict[str, float | int]:
    """Mean per-joint position error over a joint subset.

    Parameters
    ----------
    err : (F, J) float, m. From :func:`joint_errors`; NaN = missing.
    names : J names, the column order of ``err``.
    subset : the joints averaged (default: the 12 limb joints).

    Returns
    -------
    ``mpjpe_cm``: mean of the finite errors over all frames and ``subset`` joints, cm
    (NaN if none is finite). ``missing_fraction``: the fraction of the F x len(subset)
    entries that are NaN. ``entries`` and ``entries_finite``: the counts.
    """
    err = _check_err(err, names)
    unknown = [s for s in subset if s not in names]
    if unknown:
        raise ValueError(f"subset: joint(s) {', '.join(unknown)} not among names")
    cols = err[:, [list(names).index(s) for s in subset]]
    finite = np.isfinite(cols)
    n, n_ok = int(cols.size), int(finite.sum())
    return {
        "mpjpe_cm": float(cols[finite].mean() * _CM_PER_M) if n_ok else float("nan"),
        "missing_fraction": (n - n_ok) / n if n else float("nan"),
        "entries": n,
        "entries_finite": n_ok,
    }


def swap_flags(
    est_joints: np.ndarray,
    truth_joints: np.ndarray,
    *,
    names: Sequence[str] = JOINTS,
    margin_m: float = SWAP_MARGIN_M,
    pairs: dict[str, tuple[str, str]] = SWAP_PAIRS,
) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Per frame and left/right pair: is the estimate's labelling swapped?

    For a pair (L, R) with truth (Lt, Rt), a frame is a *swap* when
    ``|L - Lt| + |R - Rt| > |L - Rt| + |R - Lt| + margin_m``: the estimate matches the
    truth better, by more than the margin, with its left and right exchanged.

    Parameters
    ----------
    est_joints, truth_joints : (F, J, 3) float, m, joints in ``names`` order.
    margin_m : the margin in m (default 0.02).
    pairs : ``{pair name: (left joint, right joint)}`` (default: wrists as "hands",
        ankles as "feet").

    Returns
    -------
    ``{pair name: (swapped (F,) bool, evaluated (F,) bool)}``; ``evaluated`` is False
    where any of the four positions is NaN, and ``swapped`` is then False.
    """
    est = _check_points("est_joints", est_joints)
    truth = _check_points("truth_joints", truth_joints)
    if est.shape != truth.shape or est.shape[1] != len(names):
        raise ValueError(
            f"est_joints and truth_joints: expected the same (F, {len(names)}, 3) shape, got {est.shape} and {truth.shape}"
        )
    out = {}
    for pair, (left, right) in pairs.items():
        il, ir = list(names).index(left), list(names).index(right)
        L, R, Lt, Rt = est[:, il], est[:, ir], truth[:, il], truth[:, ir]
        same = np.linalg.norm(L - Lt, axis=1) + np.linalg.norm(R - Rt, axis=1)
        crossed = np.linalg.norm(L - Rt, axis=1) + np.linalg.norm(R - Lt, axis=1)
        evaluated = np.isfinite(same) & np.isfinite(crossed)
        swapped = evaluated & (same > crossed + margin_m)  # NaN compares False
        out[pair] = (swapped, evaluated)
    return out


def swap_rate(
    est_joints: np.ndarray,
    truth_joints: np.ndarray,
    *,
    names: Sequence[str] = JOINTS,
    margin_m: float = SWAP_MARGIN_M,
    pairs: dict[str, tuple[str, str]] = SWAP_PAIRS,
) -> dict:
    """Fraction of frames whose left/right labelling is swapped (:func:`swap_flags`).

    A frame counts as swapped if any pair is swapped in it. Rates are over the frames
    that could be evaluated: for a pair, frames with all four positions finite; for
    ``rate`` (any pair), frames where at least one pair could be evaluated.

    Returns
    -------
    ``{"rate", "frames_swapped", "frames_evaluated", "frames", "margin_cm",
    "pairs": {pair: {"rate", "frames_swapped", "frames_evaluated"}}}``; rates are
    fractions (0-1), NaN when nothing could be evaluated.
    """
    flags = swap_flags(est_joints, truth_joints, names=names, margin_m=margin_m, pairs=pairs)
    n_frames = int(np.asarray(est_joints).shape[0])
    any_swapped = np.zeros(n_frames, dtype=bool)
    any_evaluated = np.zeros(n_frames, dtype=bool)
    per_pair = {}
    for pair, (swapped, evaluated) in flags.items():
        any_swapped |= swapped
        any_evaluated |= evaluated
        n_ev = int(evaluated.sum())
        per_pair[pair] = {
            "rate": int(swapped.sum()) / n_ev if n_ev else float("nan"),
            "frames_swapped": int(swapped.sum()),
            "frames_evaluated": n_ev,
        }
    n_ev = int(any_evaluated.sum())
    return {
        "rate": int(any_swapped.sum()) / n_ev if n_ev else float("nan"),
        "frames_swapped": int(any_swapped.sum()),
        "frames_evaluated": n_ev,
        "frames": n_frames,
        "margin_cm": margin_m * _CM_PER_M,
        "pairs": per_pair,
    }


def blob_errors(est: np.ndarray, truth: np.ndarray, names: Sequence[str] = BLOBS) -> dict[str, dict[str, float | int]]:
    """Per-blob summary of 3-D blob position errors.

    Parameters
    ----------
    est : (F, B, 3) float, m. Fused blob centres; NaN where not fused.
    truth : (F, B, 3) float, m. True blob centres (``truth/blobs3d.csv``).
    names : B blob names (default ``conventions.BLOBS``).

    Returns
    -------
    As :func:`summarise_joint_errors`: ``{blob: {"median_cm", "p95_cm", "mean_cm",
    "coverage", "frames", "frames_finite"}}``.
    """
    est = _check_points("est", est)
    if est.shape[1] != len(names):
        raise ValueError(f"est: expected (F, {len(names)}, 3), got {est.shape}")
    return summarise_joint_errors(joint_errors(est, truth), names)
