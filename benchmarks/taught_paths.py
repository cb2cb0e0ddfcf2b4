"""Hand-drawn-like demonstrations, as the viewer's teach handle records them, and what teaching does.

A person drags the handle from the active path's start through a few places and lets go
somewhere else. :func:`hand_drawn_path` makes such a path: minimum-jerk strokes between random
via points (how people move a pointer), a slow drift and a tremor of about a millimetre, sampled
at viser's drag rate (a pointermove every ~50 ms, with jitter), then resampled at the viewer's
step as :meth:`app.viewer.viewer.Viewer.learn_path` does. ``jerky=True`` makes straight strokes
with sudden stops and a rougher hand.

Run ``python -m benchmarks.taught_paths`` for the table of the report: for each path the
feasibility step's changes, the DMP's fit error, and the taught target's error after 30
iterations at the default gains (REST, as a user would). ``--sweep`` (with ``--jerky``) counts
how many of 20 random paths of 3-15 s end below 2 mm (``--eq10``: with Eq. (10)'s learning error).
"""

from __future__ import annotations

import sys

import numpy as np

DRAG_RATE = 20.0  # [Hz], viser's throttled pointermove during a drag
TEACH_DT = 0.01  # [s], the viewer's resampling step (app.viewer.viewer.TEACH_DT)


def hand_drawn_path(
    seed: int, duration: float, start=(1.0, 1.5), n_via: int | None = None, spread: float = 0.6, jerky: bool = False
) -> np.ndarray:
    """Positions (K, 2) [m] at TEACH_DT of a dragged path lasting about ``duration`` [s]."""
    rng = np.random.default_rng(seed)
    n_via = n_via or int(rng.integers(3, 6))
    start = np.asarray(start, float)
    via = [start]
    for _ in range(n_via):
        r, a = spread * np.sqrt(rng.uniform(0.1, 1.0)), rng.uniform(0, 2 * np.pi)
        via.append(start + r * np.array([np.cos(a), np.sin(a)]))
    weights = rng.uniform(0.6, 1.4, n_via)
    seg = duration * weights / weights.sum()  # [s] per stroke
    t_knots = np.concatenate([[0.0], np.cumsum(seg)])
    # the pointer events: 20 Hz with +-30 % jitter
    t_ev = [0.0]
    while t_ev[-1] < duration:
        t_ev.append(t_ev[-1] + rng.uniform(0.7, 1.3) / DRAG_RATE)
    t_ev = np.minimum(np.array(t_ev), duration)
    k = np.clip(np.searchsorted(t_knots, t_ev, side="right") - 1, 0, n_via - 1)
    s = (t_ev - t_knots[k]) / seg[k]
    if not jerky:
        s = 10 * s**3 - 15 * s**4 + 6 * s**5  # minimum jerk within a stroke
    a, b = np.array(via)[k], np.array(via)[k + 1]
    p = a + s[:, None] * (b - a)
    drift = 0.02 * np.sin(2 * np.pi * t_ev[:, None] / duration * rng.uniform(1, 3, 2) + rng.uniform(0, 6, 2))
    tremor = rng.normal(0.0, 0.004 if jerky else 0.001, p.shape)
    p = p + drift + tremor
    t = np.arange(0.0, t_ev[-1], TEACH_DT)
    return np.stack([np.interp(t, t_ev, p[:, 0]), np.interp(t, t_ev, p[:, 1])], axis=1)


CASES = (  # (name, seed, duration [s], jerky)
    ("3 s", 1, 3.0, False),
    ("6 s", 2, 6.0, False),
    ("9 s", 3, 9.0, False),
    ("12 s", 4, 12.0, False),
    ("15 s", 5, 15.0, False),
    ("3 s jerky", 6, 3.0, True),
)


def run(path: np.ndarray, iterations: int = 30, error: str | None = None) -> tuple[dict, list[float], int]:
    """Teach ``path`` through REST in a fresh 2-target lab and step ``iterations`` times: the
    reply, the taught target's RMS error per iteration [m] and the number of diverged iterations.
    ``error``: the learning error to use (``"inverse"``, ``"eq10"``; None: the lab's default)."""
    from fastapi.testclient import TestClient

    from app.main import create_app
    from app.settings import Settings
    from benchmarks.common import SCRIPT

    settings = Settings(viewer=False, realtime=False, n_targets=2, pace="fast")
    # As a script talks to the lab: to its own address, with X-CMP-Lab (README, Access).
    with TestClient(create_app(settings), base_url=f"http://127.0.0.1:{settings.port}", headers=SCRIPT) as client:
        if error is not None:
            client.patch("/api/config", json={"gains": {"learning_error": error}})
        r = client.post("/api/demonstrations", json={"dt": TEACH_DT, "positions": path.tolist()})
        if r.status_code != 200:
            return r.json(), [], 0
        for _ in range(iterations):
            client.post("/api/learning/step")
        h = client.get("/api/history").json()["iterations"]
        j = r.json()["target_index"]
        return r.json(), [e["targets"][j]["rms_error_m"] for e in h], sum(e["diverged"] for e in h)


def sweep(n: int = 20, iterations: int = 30, jerky: bool = False, error: str | None = None) -> None:
    """n random paths (seeds 100..., durations uniform in 3-15 s): how many end below 2 mm."""
    rng = np.random.default_rng(0)
    ok = 0
    for seed in range(100, 100 + n):
        duration = float(rng.uniform(3.0, 15.0))
        reply, err, n_div = run(hand_drawn_path(seed, duration, jerky=jerky), iterations, error)
        good = bool(err) and err[-1] < 0.002 and n_div == 0
        ok += good
        slow = reply.get("feasibility", {}).get("slow_factor", float("nan"))
        final = err[-1] * 1e3 if err else float("nan")
        print(f"seed {seed} {duration:5.1f} s  slowed x{slow:.2f}  final {final:.2f} mm  diverged {n_div}  {good}")
        sys.stdout.flush()
    print(f"{ok} of {n} below 2 mm without divergence after {iterations} iterations")


def main(iterations: int = 30) -> None:
    print("| path | fit error [mm] | feasibility | error it. 1 [mm] | error it. 30 [mm] | diverged |")
    print("| --- | --- | --- | --- | --- | --- |")
    for name, seed, duration, jerky in CASES:
        path = hand_drawn_path(seed, duration, n_via=7 if jerky else None, jerky=jerky)
        demo, err, n_div = run(path, iterations)
        if not err:
            print(f"| {name} | refused: {demo} |")
            continue
        print(
            f"| {name} | {demo['fit_error_m'] * 1e3:.2f} | {demo['message']} | "
            f"{err[0] * 1e3:.1f} | {err[-1] * 1e3:.2f} | {n_div} |"
        )
        sys.stdout.flush()


if __name__ == "__main__":
    if "--sweep" in sys.argv:
        sweep(jerky="--jerky" in sys.argv, error="eq10" if "--eq10" in sys.argv else None)
    else:
        main()
