"""`netdsl compare RUN_A RUN_B`: field-by-field differences between two scene runs.

Both runs are read from their XDMF/HDF5 series (``fields.xdmf`` + ``fields.h5``, see
:class:`netdsl.output.writers.TimeSeriesWriter`). At each compared output time, the run on the coarser
mesh (fewer vertices) is interpolated linearly (P1) onto the vertices of the finer mesh in the
reference configuration; identical meshes are compared vertex by vertex. Compared fields:
``u`` (|u_A - u_B|, mm, against the range of |u|), ``J``, ``trsig`` (MPa), ``theta`` and every
species both runs hold. Statistics are over the finer mesh's vertices (not volume weighted).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from netdsl.errors import NetdslError
from netdsl.output.reader import Run
from netdsl.output.writers import atomic_write_text

TIME_TOL = 1e-9  # output times closer than this (year) are the same time
NOT_SPECIES = {"u", "J", "Je", "Jg", "theta", "trsig", "k_theta", "phi", "sigma"}
STATS = ("p5", "p50", "p95", "max")
COLUMNS = ["t", "field", *STATS, "range", *(f"{s}_pct" for s in STATS)]


class CompareError(NetdslError):
    """Runs that cannot be compared."""


# ----------------------------------------------------------------------------- interpolation

class P1Interpolator:
    """Linear interpolation from the vertices of a tet mesh (points [nv,3], tets [ne,4]) to
    query points [nq,3] (same units).

    Each query is located in a tet among the nearest tet centroids (barycentrics >= -tol).
    A query outside every candidate (e.g. a curved wall approximated by a coarser polygon)
    takes the nearest candidate tet with its barycentrics clamped to >= 0 and renormalised;
    ``outside`` [nq] is the distance (mm) from the query to that point (at least its distance
    to the mesh), 0 for located queries.
    """

    def __init__(self, points: np.ndarray, tets: np.ndarray, queries: np.ndarray,
                 tol: float = 1e-10, candidates: tuple[int, ...] = (8, 32, 128)):
        points, tets = np.asarray(points, float), np.asarray(tets, np.int64)
        queries = np.asarray(queries, float)
        self.tets = tets
        p0 = points[tets[:, 0]]
        edges = np.stack([points[tets[:, i]] - p0 for i in (1, 2, 3)], axis=2)  # [ne,3,3]
        inverse = np.linalg.inv(edges)
        tree = cKDTree(p0 + edges.sum(axis=2) / 4.0)
        nq = len(queries)
        self.cells = np.zeros(nq, dtype=np.int64)
        self.bary = np.zeros((nq, 4))
        self.outside = np.full(nq, np.inf)
        todo = np.arange(nq)
        for k in candidates:
            k = min(k, len(tets))
            for chunk in np.array_split(todo, max(1, len(todo) * k // 100_000)):
                if len(chunk):
                    self._locate(points, p0, inverse, tree, queries, chunk, k, tol)
            todo = todo[self.outside[todo] > 0]
            if k == len(tets) or not len(todo):
                break

    def _locate(self, points, p0, inverse, tree, queries, ids, k, tol):
        x = queries[ids]
        cand = tree.query(x, k=k)[1].reshape(len(ids), k)  # [n,k]
        lam = np.einsum("nkij,nkj->nki", inverse[cand], x[:, None, :] - p0[cand])
        lam = np.concatenate([1.0 - lam.sum(axis=2, keepdims=True), lam], axis=2)  # [n,k,4]
        inside = lam.min(axis=2) >= -tol
        clamped = np.clip(lam, 0.0, None)
        clamped /= clamped.sum(axis=2, keepdims=True)
        nearest = np.einsum("nki,nkid->nkd", clamped, points[self.tets[cand]])
        dist = np.where(inside, 0.0, np.linalg.norm(x[:, None, :] - nearest, axis=2))
        best = np.argmin(dist, axis=1)
        rows = np.arange(len(ids))
        better = dist[rows, best] < self.outside[ids]
        ids, best, rows = ids[better], best[better], rows[better]
        self.cells[ids] = cand[rows, best]
        self.bary[ids] = np.where(inside[rows, best, None], lam[rows, best], clamped[rows, best])
        self.outside[ids] = dist[rows, best]

    def __call__(self, values: np.ndarray) -> np.ndarray:
        """Vertex values [nv] or [nv,c] -> values at the queries [nq] or [nq,c]."""
        v = np.asarray(values, dtype=np.float64)[self.tets[self.cells]]  # [nq,4,...]
        return np.einsum("qi,qi...->q...", self.bary, v)


def _same_mesh(a: Run, b: Run) -> bool:
    scale = max(np.ptp(a.points, axis=0).max(), 1e-300)
    return (a.points.shape == b.points.shape and a.tets.shape == b.tets.shape
            and np.array_equal(a.tets, b.tets)
            and np.allclose(a.points, b.points, rtol=0.0, atol=1e-12 * scale))


def _volume(points, tets) -> float:
    p = points[tets]
    return float(np.abs(np.einsum("ij,ij->i", np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]),
                                  p[:, 3] - p[:, 0])).sum() / 6.0)


def _check_same_domain(fine: Run, coarse: Run, tol: float = 0.05) -> None:
    """Reject meshes whose bounding boxes differ by more than ``tol`` x the diagonal or whose
    volumes differ by more than ``tol`` (relative)."""
    lo_f, hi_f = fine.points.min(axis=0), fine.points.max(axis=0)
    lo_c, hi_c = coarse.points.min(axis=0), coarse.points.max(axis=0)
    diag = np.linalg.norm(hi_f - lo_f)
    shift = max(np.abs(lo_f - lo_c).max(), np.abs(hi_f - hi_c).max())
    vf, vc = _volume(fine.points, fine.tets), _volume(coarse.points, coarse.tets)
    if shift > tol * diag or abs(vf - vc) > tol * vf:
        raise CompareError(
            f"{fine.path} and {coarse.path} do not mesh the same domain: bounding boxes "
            f"{lo_f.round(4).tolist()}-{hi_f.round(4).tolist()} vs {lo_c.round(4).tolist()}-"
            f"{hi_c.round(4).tolist()} mm, volumes {vf:.6g} vs {vc:.6g} mm^3")


# ----------------------------------------------------------------------------- comparison

def common_times(ta: np.ndarray, tb: np.ndarray,
                 tol: float = TIME_TOL) -> list[tuple[float, int, int]]:
    """(t, step in A, step in B) for every time of ``ta`` that ``tb`` has to within ``tol``."""
    tb = np.asarray(tb, dtype=np.float64)
    pairs = []
    for i, t in enumerate(np.asarray(ta, dtype=np.float64)):
        j = int(np.argmin(np.abs(tb - t))) if len(tb) else -1
        if j >= 0 and abs(tb[j] - t) <= tol:
            pairs.append((float(t), i, j))
    return pairs


def difference_stats(diff: np.ndarray, reference: np.ndarray) -> dict[str, float]:
    """5/50/95th percentiles and max of ``diff`` [n] (>= 0), ``range`` = ptp(reference), and
    each statistic in percent of the range (nan when the range is 0). A uniform field (ptp
    within round-off, ≤ 1e-9 of its magnitude) has its magnitude as the range instead: its
    ptp is rounding noise, and a percentage of that says nothing."""
    diff = np.asarray(diff, dtype=np.float64)
    p5, p50, p95 = np.percentile(diff, [5, 50, 95])
    spread = float(np.ptp(reference))
    magnitude = float(np.max(np.abs(reference))) if np.size(reference) else 0.0
    scale = spread if spread > 1e-9 * magnitude else magnitude
    row = {"p5": p5, "p50": p50, "p95": p95, "max": diff.max(), "range": scale}
    for s in STATS:
        row[f"{s}_pct"] = 100.0 * row[s] / row["range"] if row["range"] > 0 else np.nan
    return {k: float(v) for k, v in row.items()}


def _compared_fields(a: Run, b: Run, ia: int, ib: int) -> list[str]:
    both = [n for n in a.steps[ia] if n in b.steps[ib]]
    mech = [n for n in ("u", "J", "trsig", "theta") if n in both]
    species = [n for n in both if n not in NOT_SPECIES and a.kinds.get(n) == "Scalar"
               and b.kinds.get(n) == "Scalar"]
    return mech + species


@dataclass
class Comparison:
    """Result of :func:`compare_runs`: one row per (time, field) with the keys of ``COLUMNS``;
    ``diffs`` holds the abs differences [nv_fine] at the last compared time."""

    fine: Run
    coarse: Run
    interpolated: bool
    outside_count: int
    outside_max: float
    rows: list[dict]
    diffs: dict[str, np.ndarray]


def compare_runs(a: Run, b: Run, time: float | None = None, all_times: bool = False) -> Comparison:
    """Compare runs ``a`` and ``b`` at the final common output time, at ``time``, or at every
    common time (``all_times``)."""
    pairs = common_times(a.times, b.times)
    if not pairs:
        raise CompareError(f"{a.path} (t = {_times_text(a.times)}) and {b.path} "
                           f"(t = {_times_text(b.times)}) have no common output time")
    if time is not None:
        pairs = [p for p in pairs if abs(p[0] - time) <= TIME_TOL]
        if not pairs:
            raise CompareError(f"--time {time:g}: not an output time of both runs (common: "
                               f"{_times_text([p[0] for p in common_times(a.times, b.times)])})")
    elif not all_times:
        pairs = pairs[-1:]
    swap = len(b.points) > len(a.points)
    fine, coarse = (b, a) if swap else (a, b)
    interp = None
    if not _same_mesh(fine, coarse):
        _check_same_domain(fine, coarse)
        interp = P1Interpolator(coarse.points, coarse.tets, fine.points)
    rows, diffs = [], {}
    for t, ia, ib in pairs:
        i_fine, i_coarse = (ib, ia) if swap else (ia, ib)
        names = _compared_fields(a, b, ia, ib)
        if not names:
            raise CompareError(f"{a.path} and {b.path} have no common field at t = {t:g} "
                               f"(compared: u, J, trsig, theta, species)")
        diffs = {}
        for name in names:
            vf = fine.read(i_fine, name)
            vc = coarse.read(i_coarse, name)
            vc = vc if interp is None else interp(vc)
            if vf.shape != vc.shape:
                raise CompareError(f"field {name!r} at t = {t:g}: shapes {vf.shape} and "
                                   f"{vc.shape} differ")
            if vf.ndim == 2:  # vector: norm of the difference against the range of the norm
                diffs[name] = np.linalg.norm(vf - vc, axis=1)
                reference = np.linalg.norm(vf, axis=1)
            else:
                diffs[name], reference = np.abs(vf - vc), vf
            rows.append({"t": t, "field": name, **difference_stats(diffs[name], reference)})
    outside = np.zeros(0) if interp is None else interp.outside
    return Comparison(fine, coarse, interp is not None, int((outside > 0).sum()),
                      float(outside.max(initial=0.0)), rows, diffs)


def failures(rows: list[dict], rtol: float) -> list[dict]:
    """Rows whose 95th-percentile difference exceeds ``rtol`` x range."""
    return [r for r in rows if r["p95"] > rtol * r["range"]]


# ----------------------------------------------------------------------------- reporting

def _times_text(times) -> str:
    times = list(times)
    shown = ", ".join(f"{t:g}" for t in times[:6])
    return shown + (f", ... {times[-1]:g}" if len(times) > 6 else "")


def format_table(c: Comparison) -> str:
    """Human-readable report of a :class:`Comparison`."""
    lines = [f"finer:   {c.fine.path} ({len(c.fine.points)} vertices, {len(c.fine.tets)} tets)",
             f"coarser: {c.coarse.path} ({len(c.coarse.points)} vertices, "
             f"{len(c.coarse.tets)} tets)"]
    if c.interpolated:
        outside = (f"{c.outside_count} vertices outside the coarser mesh by up to "
                   f"{c.outside_max:.3g} mm (nearest tet, clamped)" if c.outside_count
                   else "all vertices inside the coarser mesh")
        lines.append(f"coarser run interpolated (P1) onto the finer mesh's vertices; {outside}")
    else:
        lines.append("same mesh: compared vertex by vertex")
    head = (f"{'field':<10}" + "".join(f"{s:>11}" for s in STATS) + f"{'range':>11}"
            + "".join(f"{s + ' %':>9}" for s in STATS))
    t_prev = None
    for r in c.rows:
        if r["t"] != t_prev:
            lines += ["", f"t = {r['t']:g}   |difference| over {len(c.fine.points)} vertices",
                      head]
            t_prev = r["t"]
        lines.append(f"{r['field']:<10}" + "".join(f"{r[s]:>11.3g}" for s in STATS)
                     + f"{r['range']:>11.3g}" + "".join(f"{r[s + '_pct']:>9.3g}" for s in STATS))
    return "\n".join(lines)


def write_csv(rows: list[dict], path: str | Path) -> None:
    """One line per (time, field) with ``COLUMNS``; written atomically."""
    lines = [",".join(COLUMNS)]
    for r in rows:
        lines.append(",".join(r[k] if k == "field" else repr(float(r[k])) for k in COLUMNS))
    atomic_write_text(path, "\n".join(lines) + "\n")


def plot_histograms(c: Comparison, path: str | Path) -> None:
    """Histogram per field of the abs difference at the last compared time, p95 marked."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from netdsl.output.plots import save

    names = list(c.diffs)
    ncol = min(3, len(names))
    nrow = -(-len(names) // ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(3.6 * ncol, 2.8 * nrow), squeeze=False)
    t = c.rows[-1]["t"]
    last = {r["field"]: r for r in c.rows if r["t"] == t}
    for ax, name in zip(axes.flat, names):
        ax.hist(c.diffs[name], bins=40, color="tab:blue")
        ax.axvline(last[name]["p95"], color="tab:red", lw=1, label="95th pct")
        ax.set_title(f"{name} (range {last[name]['range']:.3g})", fontsize=9)
        ax.set_xlabel("|difference|", fontsize=8)
        ax.set_ylabel("vertices", fontsize=8)
        ax.tick_params(labelsize=7)
    for ax in list(axes.flat)[len(names):]:
        ax.set_visible(False)
    axes.flat[0].legend(fontsize=7)
    fig.suptitle(f"{c.fine.path.name} (finer) vs {c.coarse.path.name}, t = {t:g}", fontsize=10)
    fig.tight_layout()
    save(fig, path)
