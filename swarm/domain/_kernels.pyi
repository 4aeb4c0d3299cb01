"""Compiled geometry kernels (``_kernels.c``); see that file for what each computes."""

import numpy as np

def visibility(edges: np.ndarray, px: float, py: float, r: float, arc_step: float, /) -> bytes:
    """(E, 2, 2) float64 edges, C-contiguous -> bytes of the (n, 2) float64 polygon."""

def safe_points(ring: np.ndarray, points: np.ndarray, radius: float, /) -> bytes:
    """(n, 2) ring and (N, 2) points, float64, C-contiguous -> bytes of (N,) uint8."""

def feasible(rings: np.ndarray, offsets: np.ndarray, candidates: np.ndarray, radius: float, separation: float, /) -> bytes:
    """(V, 2) rings, (M + 1,) int64 offsets, (N, M, 2) candidates -> bytes of (N,) uint8."""

def union_area(rings: np.ndarray, offsets: np.ndarray, centres: np.ndarray = ..., /) -> float:
    """(V, 2) rings, (M + 1,) int64 offsets[, (M, 2) centres] -> the union's area; -1.0 if a ring crosses itself or is not finite."""
