"""Generated scenarios for scaling: a large area with scattered obstacles and M robots."""

from __future__ import annotations

import math

import numpy as np


def scattered(m: int, *, size: float = 60.0, obstacles: int = 24, seed: int = 0, r: float = 6.0) -> str:
    """TOML text: a size x size square, ``obstacles`` random boxes, m robots on a grid near a corner."""
    rng = np.random.default_rng(seed)
    boxes: list[tuple[float, float, float, float]] = []
    clear = (0.0, 0.0, 1.2 * math.ceil(math.sqrt(m)) + 2.0)  # keep the start corner free
    while len(boxes) < obstacles:
        w, h = rng.uniform(1.0, 5.0, size=2)
        x, y = rng.uniform(2.0, size - 2.0 - w), rng.uniform(2.0, size - 2.0 - h)
        if x < clear[2] and y < clear[2]:
            continue
        # Keep at least 1.5 m between boxes so the free space stays connected.
        if any(x < bx + bw + 1.5 and bx < x + w + 1.5 and y < by + bh + 1.5 and by < y + h + 1.5 for bx, by, bw, bh in boxes):
            continue
        boxes.append((float(x), float(y), float(w), float(h)))
    lines = [f'name = "scattered{m}"', f"seed = {seed}", "[environment]", f"boundary = [[0,0],[{size},0],[{size},{size}],[0,{size}]]", "obstacles = ["]
    for x, y, w, h in boxes:
        lines.append(f"  [[{x:.3f},{y:.3f}],[{x + w:.3f},{y:.3f}],[{x + w:.3f},{y + h:.3f}],[{x:.3f},{y + h:.3f}]],")
    lines.append("]")
    side = math.ceil(math.sqrt(m))
    for i in range(m):
        lines += ["[[robots]]", f"start = [{1.0 + 1.2 * (i % side):.2f}, {1.0 + 1.2 * (i // side):.2f}]", f"range = {r}"]
    return "\n".join(lines) + "\n"
