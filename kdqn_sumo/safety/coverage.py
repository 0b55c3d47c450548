"""How well the inspector's prediction covers what SUMO's HDVs really did (issue 30, item 7).

A measurement, not part of the layer: nothing here is called while an episode runs, and nothing
the layer computes changes. ``scripts/prediction_coverage.py`` runs the episodes; this module
holds what can be checked without SUMO (``tests/test_coverage.py``).

At a decision the inspector predicts every neighbour within D_safe by its hypotheses
(:func:`kdqn_sumo.safety.prediction.hypotheses`), each sampled at the instants
:func:`~kdqn_sumo.safety.prediction.sample_times` (T_n steps of ``prediction_dt``, ``substeps``
checks each: 0, 0.25, ..., 4 s with T_n = 8), as the rectangle's centre. It then tests the
ego's rectangle, grown by ``margin_longitudinal`` (2.35 m) at each end and ``margin_lateral``
(1.05 m) on each side, against the neighbour's bare rectangle at each of those instants.

The measure, for one (decision, neighbour) pair and one instant: the displacement ``d`` of the
HDV's actual centre (SUMO's fcd output, the front bumper moved back half a length along its
heading, exactly as :func:`~kdqn_sumo.safety.prediction.centre` does, linearly interpolated
between SUMO's 0.1 s steps) from each hypothesis' predicted centre, taken in the ego's frame at
that instant (its actual heading). The overlap test absorbs such an error exactly when ``d``
lies inside the margin box, ``|d_lon| <= margin_longitudinal`` and ``|d_lat| <=
margin_lateral``: the bare ego then touches the real HDV only where its grown rectangle touches
the predicted one (Minkowski sum; the ego taken where it was predicted). The instant's *excess*
is the Euclidean distance from ``d`` to that box (0 inside it), minimised over the hypotheses;
the pair is *covered* if every observed instant's excess is 0, and its excess is the largest.
Beside it, ``err`` is the plain Euclidean distance to the nearest hypothesis, and at the worst
instant the nearest hypothesis' error split along and across its own predicted path
(:func:`path_offsets`; along: its speed was wrong; across: its path was, a lane change, the
wrong exit, a path model off SUMO's lane).
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from kdqn_sumo.safety.config import InspectorConfig
from kdqn_sumo.safety.prediction import Forecast, Hypothesis
from kdqn_sumo.world.records import VehicleState

ROAD_PARTS = ("ring", "entrance", "junction", "exit")
_TIME_TOL = 1e-6  # [s] an instant counts as observed up to this past the last fcd step


def road_part(lane_id: str) -> str:
    """The part of the roundabout a SUMO lane id belongs to: ``junction`` for the internal lanes
    (``:m..`` where an entrance merges, ``:d..`` where an exit leaves), ``entrance`` (``in*``),
    ``exit`` (``out*``) or ``ring`` (``ring_*``).

    Raises:
        ValueError: a lane of none of these.
    """
    if lane_id.startswith(":"):
        return "junction"
    for prefix, part in (("in", "entrance"), ("out", "exit"), ("ring", "ring")):
        if lane_id.startswith(prefix):
            return part
    raise ValueError(f"lane {lane_id!r} is on no part of the roundabout")


def hypothesis_kind(h: Hypothesis) -> str:
    """A short name of what a hypothesis assumes: ``const`` (its speed kept), ``accel`` (its
    current acceleration held), ``idm`` (speeding up or slowing to the HDVs' desired speed),
    ``to-outer`` (changing to the outer ring lane)."""
    if h.lane_shift:
        return "to-outer"
    if h.accel == 0.0:
        return "const"
    return "accel" if h.accel == h.vehicle.accel else "idm"


@dataclass(frozen=True, slots=True)
class Predicted:
    """One neighbour's hypotheses as the inspector samples them: H rows, K instants."""

    vehicle: VehicleState  # the neighbour at the decision
    kinds: tuple[str, ...]  # (H,) hypothesis_kind of each row
    z: np.ndarray  # (H, K) predicted centre, x + i y [m]
    u: np.ndarray  # (H, K) predicted heading, a unit complex number


def predicted(fc: Forecast) -> dict[str, Predicted]:
    """Every neighbour of a forecast (those within D_safe) with its hypotheses sampled at the
    forecast's instants ``fc.t``: the inspector's own arrays (:meth:`Forecast.samples`)."""
    hyps = fc.hyps
    if not hyps:
        return {}
    s = fc.samples()
    rows: dict[str, list[int]] = {}
    for j, h in enumerate(hyps):
        rows.setdefault(h.vehicle.id, []).append(j)
    return {
        vid: Predicted(
            hyps[js[0]].vehicle,
            tuple(hypothesis_kind(hyps[j]) for j in js),
            s.z[js],
            s.u[js],
        )
        for vid, js in rows.items()
    }


# ---------------------------------------------------------------------------------------------
# What SUMO's vehicles did: the fcd output


@dataclass(frozen=True, slots=True)
class Track:
    """One vehicle's fcd samples, in time order."""

    t: np.ndarray  # (M,) [s] SUMO's output time
    z: np.ndarray  # (M,) reference point (SUMO's position: the front bumper's middle) x + i y
    u: np.ndarray  # (M,) heading, a unit complex number
    lane: tuple[str, ...]  # (M,)

    def lane_at(self, t: float) -> str:
        """The lane at the fcd step nearest ``t``."""
        return self.lane[int(np.argmin(np.abs(self.t - t)))]


def read_tracks(path: Path, ids: Iterable[str] | None = None) -> dict[str, Track]:
    """Every vehicle's track in an fcd file (or only those of ``ids``), parsed incrementally."""
    want = None if ids is None else set(ids)
    raw: dict[str, tuple[list[float], list[complex], list[complex], list[str]]] = {}
    time = math.nan
    for event, el in ET.iterparse(path, events=("start", "end")):
        if event == "start" and el.tag == "timestep":
            time = float(el.get("time", "nan"))
        elif event == "end" and el.tag == "vehicle":
            vid = el.get("id", "")
            if want is None or vid in want:
                ts, zs, us, lanes = raw.setdefault(vid, ([], [], [], []))
                head = math.radians(90.0 - float(el.get("angle", "nan")))
                ts.append(time)
                zs.append(complex(float(el.get("x", "nan")), float(el.get("y", "nan"))))
                us.append(complex(math.cos(head), math.sin(head)))
                lanes.append(el.get("lane", ""))
        elif event == "end" and el.tag == "timestep":
            el.clear()
    return {
        vid: Track(np.array(ts), np.array(zs), np.array(us), tuple(lanes))
        for vid, (ts, zs, us, lanes) in raw.items()
    }


def _interp(t: np.ndarray, tq: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Complex ``values`` at ``t`` linearly interpolated at ``tq``; NaN outside ``t``'s span."""
    re = np.interp(tq, t, values.real)
    im = np.interp(tq, t, values.imag)
    out = re + 1j * im
    outside = (tq < t[0] - _TIME_TOL) | (tq > t[-1] + _TIME_TOL)
    out[outside] = complex(math.nan, math.nan)
    return out


def actual_centres(
    track: Track, tq: np.ndarray, vehicle: VehicleState, cfg: InspectorConfig
) -> np.ndarray:
    """The vehicle's rectangle centre at times ``tq`` (K,) as the prediction places it
    (:func:`~kdqn_sumo.safety.prediction.centre` on the fcd pose, with ``vehicle``'s length),
    interpolated between fcd steps; NaN where the track has no sample (before or after it)."""
    if cfg.position_reference == "front":
        c = track.z - 0.5 * vehicle.length * track.u
    else:
        c = track.z
    return _interp(track.t, tq, c)


def headings(track: Track, tq: np.ndarray) -> np.ndarray:
    """The heading at times ``tq`` as unit complex numbers (interpolated, normalised); NaN
    outside the track."""
    u = _interp(track.t, tq, track.u)
    mag = np.abs(u)
    return np.where(mag > 1e-9, u / np.where(mag > 1e-9, mag, 1.0), u)


# ---------------------------------------------------------------------------------------------
# The measure


def box_excess(d: np.ndarray, frame: np.ndarray, half: tuple[float, float]) -> np.ndarray:
    """Euclidean distance [m] of displacements ``d`` (complex) from the box of half extents
    ``half`` = (longitudinal, lateral) [m] centred on 0 and aligned with ``frame`` (unit complex
    headings, broadcast with ``d``); 0 inside it."""
    rel = d * np.conj(frame)
    ex_lon = np.maximum(np.abs(rel.real) - half[0], 0.0)
    ex_lat = np.maximum(np.abs(rel.imag) - half[1], 0.0)
    return np.hypot(ex_lon, ex_lat)


def path_offsets(z: np.ndarray, k: int, point: complex) -> tuple[float, float]:
    """(along, across) [m] of ``point`` from the ``k``-th of a hypothesis' sampled centres
    ``z`` (K,), measured on the polyline through them (the predicted path, extended straight
    beyond both ends): along is the arc length from sample ``k`` to the point's projection
    (> 0: further on than predicted), across the signed distance from the path (> 0: to its
    left). A path that does not move (a standing hypothesis) has no direction: along / across are
    then the offset's x / y."""
    seg = np.diff(z)
    length = np.abs(seg)
    keep = length > 1e-6
    if not keep.any():
        d = point - z[k]
        return float(d.real), float(d.imag)
    a, seg, length = z[:-1][keep], seg[keep], length[keep]
    s0 = np.concatenate([[0.0], np.cumsum(length)[:-1]])  # arc length at each segment's start
    unit = seg / length
    rel = (point - a) * np.conj(unit)  # in each segment's frame
    lo = np.where(np.arange(len(a)) == 0, -np.inf, 0.0)  # the first extends backwards,
    hi = np.where(np.arange(len(a)) == len(a) - 1, np.inf, length)  # the last forwards
    t = np.clip(rel.real, lo, hi)
    dist = np.abs(rel - t)
    j = int(np.argmin(dist))
    s_point = s0[j] + t[j]
    # arc length of sample k: the segments before it (the skipped ones are of length 0)
    s_k = float(np.sum(np.abs(np.diff(z[: k + 1]))))
    return float(s_point - s_k), float(rel[j].imag)


@dataclass(frozen=True, slots=True)
class PairCoverage:
    """The measure of one (decision, neighbour) pair (see the module's docstring)."""

    n_instants: int  # instants observed (the HDV and the ego still in SUMO's output)
    covered: bool  # every observed instant within the margin of some hypothesis
    excess_m: float  # [m] the largest excess over the observed instants (0 when covered)
    err_max_m: float  # [m] the largest Euclidean distance to the nearest hypothesis
    worst_t_s: float  # [s] after the decision, the instant of ``excess_m`` (of err when covered)
    worst_kind: str  # the hypothesis nearest (by excess) at that instant
    along_m: float  # [m] its error along its predicted path (> 0: the HDV was further on)
    across_m: float  # [m] ... and across it (> 0: to the left of the path; path_offsets)
    first_out_s: float  # [s] the first instant outside the margin (inf when covered)


def pair_coverage(
    pred: Predicted,
    t: np.ndarray,
    actual: np.ndarray,
    ego_u: np.ndarray,
    margin: tuple[float, float],
) -> PairCoverage:
    """The measure of one pair.

    Args:
        pred: the neighbour's hypotheses sampled at the instants ``t`` (K,) [s].
        actual: its actual centre at those instants (K,), NaN where not observed.
        ego_u: the ego's actual heading there (K,), unit complex, NaN where not observed.
        margin: the inspector's (longitudinal, lateral) margin [m].
    """
    obs = ~(np.isnan(actual) | np.isnan(ego_u))
    n = int(obs.sum())
    if n == 0:
        return PairCoverage(0, True, 0.0, 0.0, math.nan, "", math.nan, math.nan, math.inf)
    d = actual[None, obs] - pred.z[:, obs]  # (H, n)
    ex = box_excess(d, ego_u[None, obs], margin)
    best = np.argmin(ex, axis=0)  # (n,) the nearest hypothesis by excess
    ex_k = ex[best, np.arange(n)]
    err_k = np.abs(d).min(axis=0)
    covered = bool(np.all(ex_k <= 1e-9))
    k = int(np.argmax(err_k)) if covered else int(np.argmax(ex_k))
    h = int(best[k])
    k_all = int(np.flatnonzero(obs)[k])  # (the instant's index in t)
    along, across = path_offsets(pred.z[h], k_all, complex(actual[k_all]))
    out = ex_k > 1e-9
    return PairCoverage(
        n,
        covered,
        0.0 if covered else float(ex_k[k]),
        float(err_k.max()),
        float(t[obs][k]),
        pred.kinds[h],
        along,
        across,
        float(t[obs][int(np.argmax(out))]) if out.any() else math.inf,
    )


# ---------------------------------------------------------------------------------------------
# The summary


QUANTILES = (0.5, 0.9, 0.99)


@dataclass(frozen=True, slots=True)
class PartSummary:
    part: str
    pairs: int
    covered: int
    excess_q: tuple[float, ...]  # [m] QUANTILES and max of the excess of the uncovered pairs
    err_q: tuple[float, ...]  # [m] QUANTILES and max of err_max over all pairs

    @property
    def covered_pct(self) -> float:
        return 100.0 * self.covered / self.pairs if self.pairs else math.nan


def _quantiles(x: Sequence[float]) -> tuple[float, ...]:
    if not len(x):
        return (math.nan,) * (len(QUANTILES) + 1)
    a = np.asarray(x, dtype=float)
    return (*(float(np.quantile(a, q)) for q in QUANTILES), float(a.max()))


def summarise(rows: Sequence[Mapping[str, object]]) -> list[PartSummary]:
    """Per road part (:data:`ROAD_PARTS`, then ``all``) from rows with ``part``, ``covered``,
    ``excess_m`` and ``err_max_m``."""
    out = []
    for part in (*ROAD_PARTS, "all"):
        sel = [r for r in rows if part == "all" or r["part"] == part]
        cov = [r for r in sel if r["covered"]]
        out.append(
            PartSummary(
                part,
                len(sel),
                len(cov),
                _quantiles([float(r["excess_m"]) for r in sel if not r["covered"]]),
                _quantiles([float(r["err_max_m"]) for r in sel]),
            )
        )
    return out


def markdown_table(summary: Sequence[PartSummary]) -> str:
    """The summary as a Markdown table."""
    qs = "/".join(f"{int(100 * q)}" for q in QUANTILES) + "/max"
    lines = [
        f"| part | pairs | covered | excess of the uncovered, {qs} [m] | err, {qs} [m] |",
        "|---|---:|---:|---|---|",
    ]
    for s in summary:
        pct = f"{s.covered_pct:.1f} %" if s.pairs else "-"
        ex = " / ".join(f"{v:.2f}" for v in s.excess_q) if s.pairs > s.covered else "-"
        err = " / ".join(f"{v:.2f}" for v in s.err_q) if s.pairs else "-"
        lines.append(f"| {s.part} | {s.pairs} | {pct} | {ex} | {err} |")
    return "\n".join(lines) + "\n"


__all__ = [
    "QUANTILES",
    "ROAD_PARTS",
    "PairCoverage",
    "PartSummary",
    "Predicted",
    "Track",
    "actual_centres",
    "box_excess",
    "headings",
    "hypothesis_kind",
    "markdown_table",
    "pair_coverage",
    "path_offsets",
    "predicted",
    "read_tracks",
    "road_part",
    "summarise",
]
