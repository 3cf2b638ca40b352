"""Speeds that probe every bin edge of the speed sensor, and the published formulas (SPEC 4)
written out independently of ``torch_ising.envs.coding``, shared by the encoder and backend tests."""

from __future__ import annotations

import math

import numpy as np

EPS = np.finfo(np.float64).eps  # 2.220446049250313e-16
#: env -> (v_max, name of its paper preset's coding)
PAPER_SENSORS = {"mountain_car": (0.045, "mountain_car_published"),
                 "acrobot": (4 * math.pi, "acrobot_published")}


def published_bin(env: str, v: np.ndarray) -> np.ndarray:
    """The published experiments' bin index of each float64 speed (SPEC 4), clamped."""
    v = np.asarray(v, dtype=np.float64)
    v_max = PAPER_SENSORS[env][0]
    if env == "mountain_car":
        k = np.floor((v + v_max) / (2 * v_max + 10 * EPS) * 16)
    else:
        k = np.floor((v * (1 - 10 * EPS) + v_max) / (2 * v_max) * 16)
    return np.clip(k, 0, 15).astype(np.int64)


def uniform_bin(v: np.ndarray, v_max: float) -> np.ndarray:
    """The classic presets' bins: floor((v + v_max) / (2 v_max) * 16), clamped."""
    k = np.floor((np.asarray(v, dtype=np.float64) + v_max) / (2 * v_max) * 16)
    return np.clip(k, 0, 15).astype(np.int64)


def edge_probes(v_max: float, exact_edges: np.ndarray) -> np.ndarray:
    """-v_max, -0, 0, +v_max, the 15 nominal interior edges -v_max + j v_max / 8 and the
    coding's exact edges, each with its neighbouring floats on both sides, and speeds beyond
    the ends (float64)."""
    nominal = -v_max + 2 * v_max * np.arange(1, 16) / 16
    centre = np.array([-v_max, -0.0, 0.0, v_max], dtype=np.float64)
    points = np.concatenate((centre, nominal, np.asarray(exact_edges, dtype=np.float64)))
    around = np.concatenate((points, np.nextafter(points, -np.inf),
                             np.nextafter(points, np.inf)))
    return np.concatenate((around, [-1.5 * v_max, 1.5 * v_max]))
