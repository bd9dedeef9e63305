"""A plan as the JSON document ``shotcrete plan`` writes (the format of issue 4), and a one-line
summary of it.

``{"axis": {…}, "passes": [{"points": [{"t", "position", "direction", "surface_point", "joints"
| null, "reachable", "reason"}, …]}, …], "coverage": {"target_area_m2", "covered_fraction"},
"thickness": {"target_mm", "predicted_mean_mm", "predicted_cv", "map"}, "timings_s": {…}}``:
times in s from the start of the plan, positions in m in the base frame, ``direction`` the unit
spray axis pointing at the surface, joints in D-H order (rad / m), null where not reachable.

Each point also says whether the spray is on from it to the next (``"spray"``: off across holes
and transits, and where the joints make the nozzle much slower than asked), and how far its
spray axis is tilted from the surface normal (``"tilt_deg"``: 0, or where it was re-aimed round
an obstacle, see daemon/planning/aim.py).

Beside them, ``"transits"``: pass 1's long moves, run with the spray off as straight joint-space
legs from rest to rest (``{"from": point | −1 for the approach from the boom's posture at
planning time, "to": point, "joints": [[8] per posture], "duration_s", "closest_m", "sweeps":
null | what the legs would sweep}``; every other pass runs them backwards).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from daemon.kinematics.chain import Chain
from daemon.planning.plan import Plan


def _num(x: float, nd: int) -> float | None:
    return round(float(x), nd) if np.isfinite(x) else None


def _points(plan: Plan, k: int) -> list[dict[str, Any]]:
    pos, dirs, surf, q, ok, reason, t = plan.pass_points(k)
    tilt = np.zeros(len(pos)) if plan.tilt_deg is None else plan.tilt_deg[::1 if k % 2 == 0 else -1]
    rows = zip(np.round(t, 3).tolist(), np.round(pos, 4).tolist(), np.round(dirs, 6).tolist(),
               np.round(surf, 4).tolist(), np.round(q, 6).tolist(), ok.tolist(), reason,
               plan.pass_sprays(k).tolist(), np.round(tilt, 2).tolist(), strict=True)
    return [{"t": ti, "position": p, "direction": d, "surface_point": s,
             "joints": qi if o else None, "reachable": o, "reason": r, "spray": on, "tilt_deg": a}
            for ti, p, d, s, qi, o, r, on, a in rows]


def plan_json(plan: Plan, axis: dict[str, Any], map_file: str, timings: dict[str, float]
              ) -> dict[str, Any]:
    st = plan.stats
    return {"axis": axis,
            "passes": [{"points": _points(plan, k)} for k in range(plan.passes)],
            "coverage": {"target_area_m2": _num(st.area_m2, 3),
                         "covered_fraction": _num(st.covered, 4)},
            "thickness": {"target_mm": _num(float(np.nanmedian(plan.required_mm)), 2),
                          "predicted_mean_mm": _num(st.mean_mm, 2),
                          "predicted_cv": _num(st.cv, 4), "map": map_file},
            "transits": [{"from": t.start, "to": t.end, "joints": np.round(t.q, 6).tolist(),
                          "duration_s": _num(t.duration, 3), "closest_m": _num(t.closest_m, 3),
                          "sweeps": None if t.sweep is None else t.sweep.what}
                         for t in plan.transits],
            "timings_s": {k: round(v, 4) for k, v in timings.items()}}


def plan_summary(plan: Plan, chain: Chain) -> dict[str, Any]:
    """What an operator wants on one line: the section, how it is sprayed, what is missed."""
    st = plan.stats
    step = plan.joints.max_step
    worst = int(np.argmax(step / chain.range))
    return {"section_m": [_num(plan.region.start, 3), _num(plan.region.end, 3)],
            "arcs": len(plan.path.arcs), "points_per_pass": len(plan.path),
            "spacing_m": _num(plan.schedule.spacing, 4), "passes": plan.passes,
            "speed_m_s": [_num(float(plan.timing.speed[1:-1].min(initial=np.inf)), 3),
                          _num(float(plan.timing.speed.max()), 3)],
            "duration_s": _num(float(plan.timing.times[-1]) * plan.passes, 1),
            "reachable": _num(float(plan.reachable.mean()), 4),
            "largest_joint_step": {"joint": chain.names[worst],
                                   "value": _num(float(step[worst]), 4),
                                   "of_range": _num(float(step[worst] / chain.range[worst]), 4)},
            "predicted_mean_mm": _num(st.mean_mm, 2), "predicted_cv": _num(st.cv, 4),
            "within_tolerance": _num(st.within_tolerance, 4),
            "covered_fraction": _num(st.covered, 4), "m3_per_m": _num(st.m3_per_m, 3),
            "reaimed": int(np.count_nonzero(plan.tilt_deg)) if plan.tilt_deg is not None else 0,
            "long_moves": plan.long_moves, "detours": sum(len(t.q) > 2 for t in plan.transits),
            "sweeping_moves": len(plan.sweeping),
            "sweeping_closest_m": _num(min((m.closest_m for m in plan.sweeping), default=float("nan")), 3)}
